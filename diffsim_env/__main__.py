"""``python -m diffsim_env``: the ``diffsim`` command line."""

from diffsim_env.cli import main

raise SystemExit(main())
