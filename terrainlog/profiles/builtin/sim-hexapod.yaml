# SYNTHETIC hexapod: the logs that terrainlog.simulate writes (`simulate(robot="hexapod")`).
# Not a real robot. The bags are real ROS 2 bags (mcap or sqlite3 storage); their ground
# truth (terrain and stance of every sample) lies beside them in <name>.truth.parquet and
# <name>.stances.parquet; the terrain is also in the bag (/terrain), ingested as source labels. Leg instances are named from the topics: /leg_lf/accel -> lf.
name: sim-hexapod
robot: synthetic-hexapod
description: SYNTHETIC hexapod logs from terrainlog.simulate (not a real robot); per-leg accelerometers, taxels and force-torque, joints with motor current, IMU, DGPS, leg odometry
format: bag
rate_hz: auto
stamp: header
constants:
  synthetic: "true"
  legs: [lf, lm, lr, rf, rm, rr]
  joints: [coxa, femur, tibia]
  gait: tripod
  tripod_a: [lf, rm, lr]
  tripod_b: [rf, lm, rr]
  gait_hz: 1.0
  duty_factor: 0.6
  mass_kg: 6.0
  # Leg accelerometer: x is positive through swing and negative through stance.
  leg_accel_axis: x
  leg_accel_stance_sign: -1
  # Six normal taxels in a ring on the foot pad, at these angles (0 = forward, counter-
  # clockwise seen from above), plus one shear value per foot.
  taxel_count: 6
  taxel_angles_deg: [0, 60, 120, 180, 240, 300]
  taxel_radius_m: 0.012
channels:
  imu:
    from: {topic: /imu/data, type: sensor_msgs/msg/Imu}
    required: true
    fields:
      linear_acceleration.x: {path: linear_acceleration.x, unit: m/s^2}
      linear_acceleration.y: {path: linear_acceleration.y, unit: m/s^2}
      linear_acceleration.z: {path: linear_acceleration.z, unit: m/s^2}
      angular_velocity.x: {path: angular_velocity.x, unit: rad/s}
      angular_velocity.y: {path: angular_velocity.y, unit: rad/s}
      angular_velocity.z: {path: angular_velocity.z, unit: rad/s}
      orientation.x: {path: orientation.x, unit: "1"}
      orientation.y: {path: orientation.y, unit: "1"}
      orientation.z: {path: orientation.z, unit: "1"}
      orientation.w: {path: orientation.w, unit: "1"}
  leg_accel:
    from: {type: geometry_msgs/msg/Vector3Stamped}
    multiple: instances
    instance: '/leg_(?P<name>[a-z]+)/accel'
    required: true
    fields:
      "{name}.x": {path: vector.x, unit: m/s^2}
      "{name}.y": {path: vector.y, unit: m/s^2}
      "{name}.z": {path: vector.z, unit: m/s^2}
  taxels:
    from: {type: terrainlog_sim_msgs/msg/Taxels}
    multiple: instances
    instance: '/foot_(?P<name>[a-z]+)/taxels'
    required: true
    fields:
      "{name}.normal_0": {path: "normal[0]", unit: N}
      "{name}.normal_1": {path: "normal[1]", unit: N}
      "{name}.normal_2": {path: "normal[2]", unit: N}
      "{name}.normal_3": {path: "normal[3]", unit: N}
      "{name}.normal_4": {path: "normal[4]", unit: N}
      "{name}.normal_5": {path: "normal[5]", unit: N}
      "{name}.shear": {path: shear, unit: N}
  wrench:
    from: {type: geometry_msgs/msg/WrenchStamped}
    multiple: instances
    instance: '/foot_(?P<name>[a-z]+)/wrench'
    required: true
    fields:
      "{name}.force.x": {path: wrench.force.x, unit: N}
      "{name}.force.y": {path: wrench.force.y, unit: N}
      "{name}.force.z": {path: wrench.force.z, unit: N}
      "{name}.torque.x": {path: wrench.torque.x, unit: N*m}
      "{name}.torque.y": {path: wrench.torque.y, unit: N*m}
      "{name}.torque.z": {path: wrench.torque.z, unit: N*m}
  joints:
    from: {topic: /joint_telemetry, type: terrainlog_sim_msgs/msg/JointTelemetry}
    required: true
    by_name:
      names: name
      fields:
        position: {path: position, unit: rad}
        velocity: {path: velocity, unit: rad/s}
        effort: {path: effort, unit: N*m}
        current: {path: current, unit: A}
  gnss:
    from: {topic: /gnss/fix, type: sensor_msgs/msg/NavSatFix}
    enu: true
    fields:
      latitude: {path: latitude, unit: deg}
      longitude: {path: longitude, unit: deg}
      altitude: {path: altitude, unit: m}
  odometry:
    from: {topic: /odom, type: nav_msgs/msg/Odometry}
    fields:
      position.x: {path: pose.pose.position.x, unit: m}
      position.y: {path: pose.pose.position.y, unit: m}
      position.z: {path: pose.pose.position.z, unit: m}
      orientation.x: {path: pose.pose.orientation.x, unit: "1"}
      orientation.y: {path: pose.pose.orientation.y, unit: "1"}
      orientation.z: {path: pose.pose.orientation.z, unit: "1"}
      orientation.w: {path: pose.pose.orientation.w, unit: "1"}
      linear_velocity.x: {path: twist.twist.linear.x, unit: m/s}
      linear_velocity.y: {path: twist.twist.linear.y, unit: m/s}
      linear_velocity.z: {path: twist.twist.linear.z, unit: m/s}
      angular_velocity.z: {path: twist.twist.angular.z, unit: rad/s}
  # The terrain under the body at every sample (std_msgs/String on /terrain): per-sample
  # source labels, as the per-row terrain column of BorealTC's MIXED run, so every segment
  # gets its terrain and purity at ingest. Bags simulated without it ingest unlabelled.
  source_label:
    from: {topic: /terrain, type: std_msgs/msg/String}
    fields:
      terrain: {path: data, unit: code}
# The simulator's own message types, for bags whose storage does not carry them.
types:
  terrainlog_sim_msgs/msg/Taxels: |
    std_msgs/Header header
    float64[6] normal
    float64 shear
  terrainlog_sim_msgs/msg/JointTelemetry: |
    std_msgs/Header header
    string[] name
    float64[] position
    float64[] velocity
    float64[] effort
    float64[] current
# Run at ingest: stance phases by both rules, 0.3 m patches of the DGPS track, 2.56 s windows.
segments:
  - kind: contact
    rule: force_threshold
    channel: wrench
    field: force.z
    high: 3.0
    low: 1.5
  - kind: contact
    rule: accel_sign
    channel: leg_accel
    field: x
    window: 5
    savgol_window: 9
    savgol_order: 3
  - kind: patch
    source: gnss
    length_m: 0.3
  - kind: window
    length_s: 2.56
    stride_s: 1.28
