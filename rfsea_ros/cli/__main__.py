"""``python -m rfsea_ros.cli``: the ``rfsea`` command."""

import sys

from .main import main

sys.exit(main())
