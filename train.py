#!/usr/bin/env python
"""``python train.py --help``: the training CLI (``mrcov_cli/train.py``, also ``mrcov-train``)."""

import sys

from mrcov_cli.train import main

if __name__ == "__main__":
    sys.exit(main())
