"""``python -m movebench.cli SUBCOMMAND ...``: the ``movebench`` console script."""
import sys

from movebench.cli.main import main

sys.exit(main())
