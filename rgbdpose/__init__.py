"""rgbdpose: RGB-D object pose by local-global multi-kernel regression.

A PyTorch reimplementation of El-Gaaly, Torki, Elgammal & Singh, "RGBD Object Pose
Recognition using Local-Global Multi-Kernel Regression", ICPR 2012.

Data flows one way through the subpackages:
``data -> features -> embedding -> kernels -> regression -> metrics -> report``.
"""

__version__ = "0.1.0"
