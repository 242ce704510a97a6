#!/usr/bin/env python
"""Predict yaw of new frames with a trained run: ``python predict.py --run RUN [--category NAME] INPUT...``."""

import sys

from rgbdpose.cli.predict import predict_main

if __name__ == "__main__":
    sys.exit(predict_main())
