from rov_hil_app.cli import main

raise SystemExit(main())
