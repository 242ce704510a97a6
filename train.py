#!/usr/bin/env python
"""Fit and evaluate: ``python train.py [--config configs/default.yaml] [key=value ...]``."""

import sys

from rgbdpose.cli import train_main

if __name__ == "__main__":
    sys.exit(train_main())
