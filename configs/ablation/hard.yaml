# The "hard" rendered set (docs/data.md): the embedded set's instances and poses, but textureless
# (one uniform colour per object), seen by a 160×120 sensor (crops of ~15-50 px instead of
# ~60-200), through the kinect colour camera with twice its per-video exposure and white-balance
# drift and a per-video noise gain, and with noisier depth. No occluders. It is rendered and cached
# apart from the clean and kinect sets. Crops are letterboxed to 64 px (not 128: the objects are
# ~4x smaller); Geometric Blur's radii scale with crop_size through features.gb_reference_size
# (left at its 160, so they keep their size relative to the crop), and the keypoints' spacing is
# halved with the crop. Compare with configs/default.yaml and configs/ablation/kinect_rgb.yaml.
methods: [dhog, gsgb, mkr, mkl-f, mkl-m, mkl-learned]
data:
  crop_size: 64
  turntable:
    variant: hard
features:
  min_distance: 3
