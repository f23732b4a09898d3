"""``python -m ditto_core.synthetic OUT_DIR`` (see :func:`ditto_core.synthetic.cli.main`)."""

from ditto_core.synthetic.cli import main

raise SystemExit(main())
