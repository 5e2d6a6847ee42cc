"""``python -m lumptrack`` is the ``lumptrack`` command."""

import sys

from lumptrack.cli import main

sys.exit(main())
