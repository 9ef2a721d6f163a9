"""``python -m curve_core.cli``: the same as the ``curve`` console script."""

from curve_core.cli import main

raise SystemExit(main())
