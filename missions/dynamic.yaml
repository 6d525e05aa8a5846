# yaml-language-server: $schema=./mission.schema.json
# Dynamic obstacle scene of the paper (Table 2): two groups of four flying head-on,
# each to the other's side. Frame: metres east (x) and north (y) of `origin`.
scene: dynamic
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
time_step_s: 0.05
duration_s: 240
hold_s: 15
start: airborne
end: hold
abort: brake
uav_radius_m: 0.5
safety_distance_m: 5.0
limits: {max_speed_m_s: 8.0, max_accel_m_s2: 3.0, max_climb_m_s: 2.5, max_descent_m_s: 1.5, vel_time_constant_s: 0.3}
groups:
  - name: group1
    goal_m: [170, 170]
    altitude_m: 10
    topology: complete
    vehicles:
      - {name: g1_leader, role: leader, position_m: [20, 20], velocity_m_s: [1, 1], sysid: 1}
      - {name: g1_follower1, role: follower, position_m: [0, 0], velocity_m_s: [5, 0], offset_m: [-12, -12], sysid: 2}
      - {name: g1_follower2, role: follower, position_m: [10, 25], velocity_m_s: [0, 3], offset_m: [0, -12], sysid: 3}
      - {name: g1_follower3, role: follower, position_m: [0, 50], velocity_m_s: [2, 2], offset_m: [-12, 0], sysid: 4}
  - name: group2
    goal_m: [20, 20]
    altitude_m: 10
    topology: complete
    vehicles:
      - {name: g2_leader, role: leader, position_m: [170, 170], velocity_m_s: [-1, -1], sysid: 5}
      - {name: g2_follower1, role: follower, position_m: [190, 180], velocity_m_s: [-5, -5], offset_m: [12, 12], sysid: 6}
      - {name: g2_follower2, role: follower, position_m: [210, 155], velocity_m_s: [-3, -3], offset_m: [12, 0], sysid: 7}
      - {name: g2_follower3, role: follower, position_m: [180, 200], velocity_m_s: [-2, -2], offset_m: [0, 12], sysid: 8}
