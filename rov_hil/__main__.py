from rov_hil.cli import main

raise SystemExit(main())
