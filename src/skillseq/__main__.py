"""``python -m skillseq``: the command line (:mod:`skillseq.cli`)."""

import sys

from skillseq.cli import main

sys.exit(main())
