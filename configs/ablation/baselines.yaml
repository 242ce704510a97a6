# The paper's methods with the nearest-pose and CNN baselines in the same table.
methods: [dhog, gsgb, mkr, mkl-f, mkl-m, mkl-learned, nn-pose, nn-pose-gb, nn-pose-dhog, cnn-rgbd]
