# imu-operators.yaml with four deliberate mistakes, to show `terrainlog profile check`.
name: imu-operators
format: csv
rate_hz: 100
csv:
  files:
    imu:
      pattern: '(?P<terrain>[a-z_]+)_(?P<operator>[a-z]+)_(?P<trial>\d+)\.csv'
      time: {column: t_ms, unit: milliseconds}
  meta: [operator]
channels:
  imu:
    from: {file: imu}
    requried: true
    fields:
      linear_acceleration.x: {column: acc_x, unit: m/s^2}
      linear_acceleration.y: {column: acc_y, unit: m/s^2}
      linear_acceleration.z: {column: acc_z, unit: deg}
      angular_velocity.x: {column: gyr_x, unit: rad/s}
      angular_velocity.y: {column: gyr_y, unit: rad/s}
      angular_velocity.z: {column: gyr_z, unit: rad/s}
terrain: {group: terrain}
