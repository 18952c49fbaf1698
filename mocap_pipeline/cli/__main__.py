"""``python -m mocap_pipeline.cli``: the same as the ``mocap-pipeline`` command."""

import sys

from . import main

sys.exit(main())
