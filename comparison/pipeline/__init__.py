"""The run machinery: scene schema and validation, running one scene, the results store,
sweeps and their executors, ``egress reproduce``, the report, progress, and the CLI (the top
floor, which nothing below imports)."""
