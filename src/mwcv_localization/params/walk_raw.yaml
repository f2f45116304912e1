# Overlay of params/walk.yaml for the walk's raw GNSS (bags from `mwcv import walk-raw`):
#   mwcv fuse WALK_RAW_BAG --out OUT --params src/mwcv_localization/params/walk.yaml \
#        --params src/mwcv_localization/params/walk_raw.yaml --mode switching [--exclude-sv 27@20]
fusion:
  ros__parameters:
    # Kept explicit (whatever walk.yaml says for the RTK fixes): the sensor is carried facing
    # forward, so "no lateral/vertical velocity" holds well enough, and with three satellites
    # it is what keeps the heading observable (measured on this bag: 6 m RMS with it, > 60 m
    # without; with RTK fixes at 4 Hz it costs centimetres instead).
    nhc_enabled: true
    zupt_enabled: true
    nhc_suspension_corr_s: 0.0   # a pedestrian's gait is no squat lasting through an acceleration: the
                                 # vertical row's suspension term stays white, as measured here
