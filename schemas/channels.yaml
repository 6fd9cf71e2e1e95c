# Canonical channels of terrainlog. Every source field is mapped onto one of these fields,
# converted to the SI unit given here. "{name}" stands for an instance name the profile
# chooses (a wheel, a leg, a joint, a sensor frame).
version: 1
channels:
  imu:
    description: body IMU
    fields:
      linear_acceleration.x: m/s^2
      linear_acceleration.y: m/s^2
      linear_acceleration.z: m/s^2
      angular_velocity.x: rad/s
      angular_velocity.y: rad/s
      angular_velocity.z: rad/s
      orientation.x: "1"
      orientation.y: "1"
      orientation.z: "1"
      orientation.w: "1"
  leg_accel:
    description: per-leg three-axis accelerometer
    fields:
      "{name}.x": m/s^2
      "{name}.y": m/s^2
      "{name}.z": m/s^2
  taxels:
    description: per-foot tactile sensors; {i} numbers the normal taxels of one foot
    fields:
      "{name}.normal_{i}": N
      "{name}.shear": N
  wrench:
    description: per-wheel or per-leg force-torque
    fields:
      "{name}.force.x": N
      "{name}.force.y": N
      "{name}.force.z": N
      "{name}.torque.x": N*m
      "{name}.torque.y": N*m
      "{name}.torque.z": N*m
  joints:
    description: joint telemetry
    fields:
      "{name}.position": rad
      "{name}.velocity": rad/s
      "{name}.effort": N*m
      "{name}.current": A
      "{name}.pwm": "1"
      "{name}.voltage": V
  wheels:
    description: per-wheel speed and drive current
    fields:
      "{name}.angular_speed": rad/s
      "{name}.linear_speed": m/s
      "{name}.current": A
  gnss:
    description: DGPS fix; east/north/up are local ENU metres from the log's first fix
    fields:
      latitude: deg
      longitude: deg
      altitude: m
      east: m
      north: m
      up: m
  odometry:
    description: pose and twist from an odometry source
    fields:
      position.x: m
      position.y: m
      position.z: m
      orientation.x: "1"
      orientation.y: "1"
      orientation.z: "1"
      orientation.w: "1"
      linear_velocity.x: m/s
      linear_velocity.y: m/s
      linear_velocity.z: m/s
      angular_velocity.z: rad/s
  source_label:
    description: per-sample terrain label carried by the source; codes index the label list
    categorical: true
    fields:
      terrain: code
  travel:
    description: derived at ingest from wheel odometry or DGPS; slip per wheel where DGPS gives the ground speed
    derived: true
    fields:
      distance: m
      speed: m/s
      "{name}.slip": "1"
      "{name}.high_slip": "1"
