# Made before the plant's step was split from the control period (2026-12-24): its plant
# stepped at the 2 ms control period with SAP's near-rigid threshold at 1.0, as this line
# keeps it.
physics: {plant_time_step: 0.002, sap_near_rigid_threshold: 1.0}

# Made with the first packaged checkpoint, `default` (60 expert decisions); named here, as the
# packaged default has since changed.
teleop: {mmipn: {checkpoint: default}}
