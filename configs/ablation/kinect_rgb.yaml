# The "clean RGB" hypothesis (docs/fusion.md): the same scenes, poses, crops and depth noise as the
# default set, but the colour image goes through a Kinect v1 colour camera model (defocus and
# turntable motion blur, per-video exposure and white-balance drift, Bayer sampling, shot and
# read noise) and about 30 % of the frames have a partial occluder in front of the object (real
# geometry: in the depth map too). The set is rendered and cached apart from the clean one.
# Compare with configs/default.yaml; docs/data.md gives every constant and its source.
methods: [dhog, gsgb, mkr, mkl-f, mkl-m, mkl-learned]
data:
  turntable:
    rgb_degradation: kinect
