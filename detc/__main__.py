"""``python -m detc``: the same command as ``detc``."""

import sys

from detc.cli import main

sys.exit(main())
