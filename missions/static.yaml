# yaml-language-server: $schema=./mission.schema.json
# Static obstacle scene of the paper (Table 1): one group of four, goal (200, 200).
# Frame: metres east (x) and north (y) of `origin`; heights above the origin.
# Every field not given here takes the default documented in docs/missions.md.
scene: static
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
time_step_s: 0.05        # control period: 20 Hz
duration_s: 240          # give up (and abort) if the goal is not held by then
hold_s: 15               # hold in formation at the goal before ending
start: airborne          # spawned in flight with the table's velocities, as in the paper
end: hold                # land | hold once the hold time is over
abort: brake             # brake | land on Ctrl-C, failures and refusals
uav_radius_m: 0.5
safety_distance_m: 5.0
limits: {max_speed_m_s: 8.0, max_accel_m_s2: 3.0, max_climb_m_s: 2.5, max_descent_m_s: 1.5, vel_time_constant_s: 0.3}
obstacles:               # on the straight path of the formation from (20, 20) to (200, 200)
  - {center_m: [75, 78], radius_m: 8}
  - {center_m: [135, 128], radius_m: 10}
groups:
  - name: group1
    goal_m: [200, 200]
    altitude_m: 10
    topology: complete
    vehicles:
      - {name: leader, role: leader, position_m: [20, 20], velocity_m_s: [1, 1], sysid: 1}
      - {name: follower1, role: follower, position_m: [0, 0], velocity_m_s: [5, 0], offset_m: [-12, -12], sysid: 2}
      - {name: follower2, role: follower, position_m: [60, 5], velocity_m_s: [0, 3], offset_m: [0, -12], sysid: 3}
      - {name: follower3, role: follower, position_m: [30, 50], velocity_m_s: [2, 2], offset_m: [-12, 0], sysid: 4}
