"""The CLI's jobs: each assembles the stack for one use (simulate, compare, run, loop-test)."""
