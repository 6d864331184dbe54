# rfsea_ros parameters, ROS 2 parameter-file layout.
# Used by the nodes (--ros-args --params-file config/rfsea.yaml) and by the offline
# tools (rfsea replay --params config/rfsea.yaml, rfsea_core.load_params).
# Axis blocks: the thesis's Table 1 (identified on the stage), SI units.
/**:
  ros__parameters:
    x:
      motor_inertia: 0.64e-5            # Jm, kg m^2
      motor_damping: 0.6e-4             # Bm, N m s/rad
      load_mass: 27.0                   # Ml, kg
      load_damping: 200.0               # Bl, N s/m
      spring_mass: 10.0                 # Ms, kg
      spring_damping: 100.0             # Bs, N s/m
      spring_stiffness: 141350.0        # Ks, N/m (two 70 kN/m springs, identified)
      transmission_ratio: 7854.0        # Nm, rad/m (2.5:1 belt, 2 mm lead)
      torque_constant: 0.0136           # Kt, N m/A: placeholder, set from the motor data sheet
      motor_angle_quantum: 3.141592654e-4      # rad/count (thesis Sec. 4.3)
      spring_deformation_quantum: 9.970875121e-6  # m/count (thesis Sec. 4.3)
      motor_coulomb_friction: 0.0       # N m at the motor, 0 = unknown (the observers then fit it)
      load_coulomb_friction: 0.0        # N at the load, 0 = unknown (indistinguishable from a force)
    y:
      motor_inertia: 0.64e-5
      motor_damping: 0.6e-4
      load_mass: 27.0
      load_damping: 200.0
      spring_mass: 10.0
      spring_damping: 100.0
      spring_stiffness: 141350.0
      transmission_ratio: 7854.0
      torque_constant: 0.0136
      motor_angle_quantum: 3.141592654e-4
      spring_deformation_quantum: 9.970875121e-6
      motor_coulomb_friction: 0.0
      load_coulomb_friction: 0.0
