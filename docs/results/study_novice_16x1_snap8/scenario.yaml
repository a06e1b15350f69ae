# The novice study with MMIPN's estimates snapped to the nearest cube within 8 cm.
teleop: {mmipn: {snap_radius: 0.08}}
