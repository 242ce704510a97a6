"""rgbdpose: RGB-D object pose by local-global multi-kernel regression.

A PyTorch reimplementation of El-Gaaly, Torki, Elgammal & Singh, "RGBD Object Pose
Recognition using Local-Global Multi-Kernel Regression", ICPR 2012.

Data flows one way through the stages:
``data -> features -> embedding -> kernels -> regression -> evaluation``, then ``report`` and
``baselines`` (the CNN) beside it, ``experiment`` (the engine that runs them) and ``cli`` on top.
docs/architecture.md draws every module and the layer contract (.importlinter) that checks it.
"""

__version__ = "0.1.0"
