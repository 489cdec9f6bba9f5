# IMechE ADS-DV (FS-AI). Geometry from the ADS-DV specification; steer limit as the 2021-2025
# VCU reports it (the 2026 DBC allows 30 deg: the VCU's ANGLE_MAX is authoritative at run time).
wheelbase: 1.53
track: 1.2
length: 2.0   # body footprint for cone contact, centred on the wheelbase midpoint
width: 1.4
cg_to_rear: 0.765
wheel_radius: 0.2575
mass: 320.0
steer_max: 0.3665   # 21 deg
steer_rate_max: 1.0472  # 60 deg/s
motor_ratio: 3.5
motor_rpm_max: 4000.0
axle_torque_max: 195.0
driven_axles: [rear]
brake_decel_max: 8.0
ebs_decel: 9.0
drag_coeff: 0.6
rolling_coeff: 0.015
lat_accel_max: 9.81
accel_max: 4.0
decel_max: 6.0
