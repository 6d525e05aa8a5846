# yaml-language-server: $schema=./mission.schema.json
# Swarm scene: 96 UAVs in twelve groups of eight crossing a 400 m square (written by
# tools/swarm_mission.py). Four streams of three groups (east, west, north, south); opposite
# streams pass each other on lanes 35 m apart, the north-south streams cross the east-west
# lanes just behind those groups, and one cylinder stands on a lane of each stream. Airborne
# start at cruise speed, hold at the goals. No connections or system ids: the bundled
# simulator, ids 1..96. Frame: metres east (x) and north (y) of `origin`.
scene: swarm-100
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
time_step_s: 0.05
duration_s: 600
hold_s: 5
start: airborne
end: hold
abort: brake
uav_radius_m: 0.5
safety_distance_m: 5.0
leader: {cruise_speed_m_s: 3.0}
obstacles:
- center_m: [-110.0, 0.0]
  radius_m: 8.0
- center_m: [110.0, 35.0]
  radius_m: 8.0
- center_m: [0.0, -130.0]
  radius_m: 8.0
- center_m: [35.0, 130.0]
  radius_m: 8.0
groups:
  - name: east1
    goal_m: [200.0, -70.0]
    altitude_m: 20
    topology: complete
    vehicles:
      - {name: east1_leader, role: leader, position_m: [-200.0, -70.0], velocity_m_s: [3.0, 0.0]}
      - {name: east1_f1, role: follower, position_m: [-200.0, -80.0], velocity_m_s: [3.0, 0.0], offset_m: [0.0, -10.0]}
      - {name: east1_f2, role: follower, position_m: [-200.0, -60.0], velocity_m_s: [3.0, 0.0], offset_m: [0.0, 10.0]}
      - {name: east1_f3, role: follower, position_m: [-210.0, -75.0], velocity_m_s: [3.0, 0.0], offset_m: [-10.0, -5.0]}
      - {name: east1_f4, role: follower, position_m: [-210.0, -65.0], velocity_m_s: [3.0, 0.0], offset_m: [-10.0, 5.0]}
      - {name: east1_f5, role: follower, position_m: [-220.0, -80.0], velocity_m_s: [3.0, 0.0], offset_m: [-20.0, -10.0]}
      - {name: east1_f6, role: follower, position_m: [-220.0, -70.0], velocity_m_s: [3.0, 0.0], offset_m: [-20.0, 0.0]}
      - {name: east1_f7, role: follower, position_m: [-220.0, -60.0], velocity_m_s: [3.0, 0.0], offset_m: [-20.0, 10.0]}
  - name: east2
    goal_m: [200.0, 0.0]
    altitude_m: 20
    topology: complete
    vehicles:
      - {name: east2_leader, role: leader, position_m: [-200.0, 0.0], velocity_m_s: [3.0, 0.0]}
      - {name: east2_f1, role: follower, position_m: [-200.0, -10.0], velocity_m_s: [3.0, 0.0], offset_m: [0.0, -10.0]}
      - {name: east2_f2, role: follower, position_m: [-200.0, 10.0], velocity_m_s: [3.0, 0.0], offset_m: [0.0, 10.0]}
      - {name: east2_f3, role: follower, position_m: [-210.0, -5.0], velocity_m_s: [3.0, 0.0], offset_m: [-10.0, -5.0]}
      - {name: east2_f4, role: follower, position_m: [-210.0, 5.0], velocity_m_s: [3.0, 0.0], offset_m: [-10.0, 5.0]}
      - {name: east2_f5, role: follower, position_m: [-220.0, -10.0], velocity_m_s: [3.0, 0.0], offset_m: [-20.0, -10.0]}
      - {name: east2_f6, role: follower, position_m: [-220.0, 0.0], velocity_m_s: [3.0, 0.0], offset_m: [-20.0, 0.0]}
      - {name: east2_f7, role: follower, position_m: [-220.0, 10.0], velocity_m_s: [3.0, 0.0], offset_m: [-20.0, 10.0]}
  - name: east3
    goal_m: [200.0, 70.0]
    altitude_m: 20
    topology: complete
    vehicles:
      - {name: east3_leader, role: leader, position_m: [-200.0, 70.0], velocity_m_s: [3.0, 0.0]}
      - {name: east3_f1, role: follower, position_m: [-200.0, 60.0], velocity_m_s: [3.0, 0.0], offset_m: [0.0, -10.0]}
      - {name: east3_f2, role: follower, position_m: [-200.0, 80.0], velocity_m_s: [3.0, 0.0], offset_m: [0.0, 10.0]}
      - {name: east3_f3, role: follower, position_m: [-210.0, 65.0], velocity_m_s: [3.0, 0.0], offset_m: [-10.0, -5.0]}
      - {name: east3_f4, role: follower, position_m: [-210.0, 75.0], velocity_m_s: [3.0, 0.0], offset_m: [-10.0, 5.0]}
      - {name: east3_f5, role: follower, position_m: [-220.0, 60.0], velocity_m_s: [3.0, 0.0], offset_m: [-20.0, -10.0]}
      - {name: east3_f6, role: follower, position_m: [-220.0, 70.0], velocity_m_s: [3.0, 0.0], offset_m: [-20.0, 0.0]}
      - {name: east3_f7, role: follower, position_m: [-220.0, 80.0], velocity_m_s: [3.0, 0.0], offset_m: [-20.0, 10.0]}
  - name: west1
    goal_m: [-200.0, -35.0]
    altitude_m: 20
    topology: complete
    vehicles:
      - {name: west1_leader, role: leader, position_m: [200.0, -35.0], velocity_m_s: [-3.0, 0.0]}
      - {name: west1_f1, role: follower, position_m: [200.0, -25.0], velocity_m_s: [-3.0, 0.0], offset_m: [0.0, 10.0]}
      - {name: west1_f2, role: follower, position_m: [200.0, -45.0], velocity_m_s: [-3.0, 0.0], offset_m: [0.0, -10.0]}
      - {name: west1_f3, role: follower, position_m: [210.0, -30.0], velocity_m_s: [-3.0, 0.0], offset_m: [10.0, 5.0]}
      - {name: west1_f4, role: follower, position_m: [210.0, -40.0], velocity_m_s: [-3.0, 0.0], offset_m: [10.0, -5.0]}
      - {name: west1_f5, role: follower, position_m: [220.0, -25.0], velocity_m_s: [-3.0, 0.0], offset_m: [20.0, 10.0]}
      - {name: west1_f6, role: follower, position_m: [220.0, -35.0], velocity_m_s: [-3.0, 0.0], offset_m: [20.0, 0.0]}
      - {name: west1_f7, role: follower, position_m: [220.0, -45.0], velocity_m_s: [-3.0, 0.0], offset_m: [20.0, -10.0]}
  - name: west2
    goal_m: [-200.0, 35.0]
    altitude_m: 20
    topology: complete
    vehicles:
      - {name: west2_leader, role: leader, position_m: [200.0, 35.0], velocity_m_s: [-3.0, 0.0]}
      - {name: west2_f1, role: follower, position_m: [200.0, 45.0], velocity_m_s: [-3.0, 0.0], offset_m: [0.0, 10.0]}
      - {name: west2_f2, role: follower, position_m: [200.0, 25.0], velocity_m_s: [-3.0, 0.0], offset_m: [0.0, -10.0]}
      - {name: west2_f3, role: follower, position_m: [210.0, 40.0], velocity_m_s: [-3.0, 0.0], offset_m: [10.0, 5.0]}
      - {name: west2_f4, role: follower, position_m: [210.0, 30.0], velocity_m_s: [-3.0, 0.0], offset_m: [10.0, -5.0]}
      - {name: west2_f5, role: follower, position_m: [220.0, 45.0], velocity_m_s: [-3.0, 0.0], offset_m: [20.0, 10.0]}
      - {name: west2_f6, role: follower, position_m: [220.0, 35.0], velocity_m_s: [-3.0, 0.0], offset_m: [20.0, 0.0]}
      - {name: west2_f7, role: follower, position_m: [220.0, 25.0], velocity_m_s: [-3.0, 0.0], offset_m: [20.0, -10.0]}
  - name: west3
    goal_m: [-200.0, 105.0]
    altitude_m: 20
    topology: complete
    vehicles:
      - {name: west3_leader, role: leader, position_m: [200.0, 105.0], velocity_m_s: [-3.0, 0.0]}
      - {name: west3_f1, role: follower, position_m: [200.0, 115.0], velocity_m_s: [-3.0, 0.0], offset_m: [0.0, 10.0]}
      - {name: west3_f2, role: follower, position_m: [200.0, 95.0], velocity_m_s: [-3.0, 0.0], offset_m: [0.0, -10.0]}
      - {name: west3_f3, role: follower, position_m: [210.0, 110.0], velocity_m_s: [-3.0, 0.0], offset_m: [10.0, 5.0]}
      - {name: west3_f4, role: follower, position_m: [210.0, 100.0], velocity_m_s: [-3.0, 0.0], offset_m: [10.0, -5.0]}
      - {name: west3_f5, role: follower, position_m: [220.0, 115.0], velocity_m_s: [-3.0, 0.0], offset_m: [20.0, 10.0]}
      - {name: west3_f6, role: follower, position_m: [220.0, 105.0], velocity_m_s: [-3.0, 0.0], offset_m: [20.0, 0.0]}
      - {name: west3_f7, role: follower, position_m: [220.0, 95.0], velocity_m_s: [-3.0, 0.0], offset_m: [20.0, -10.0]}
  - name: north1
    goal_m: [-70.0, 200.0]
    altitude_m: 20
    topology: complete
    vehicles:
      - {name: north1_leader, role: leader, position_m: [-70.0, -300.0], velocity_m_s: [0.0, 3.0]}
      - {name: north1_f1, role: follower, position_m: [-60.0, -300.0], velocity_m_s: [0.0, 3.0], offset_m: [10.0, 0.0]}
      - {name: north1_f2, role: follower, position_m: [-80.0, -300.0], velocity_m_s: [0.0, 3.0], offset_m: [-10.0, 0.0]}
      - {name: north1_f3, role: follower, position_m: [-65.0, -310.0], velocity_m_s: [0.0, 3.0], offset_m: [5.0, -10.0]}
      - {name: north1_f4, role: follower, position_m: [-75.0, -310.0], velocity_m_s: [0.0, 3.0], offset_m: [-5.0, -10.0]}
      - {name: north1_f5, role: follower, position_m: [-60.0, -320.0], velocity_m_s: [0.0, 3.0], offset_m: [10.0, -20.0]}
      - {name: north1_f6, role: follower, position_m: [-70.0, -320.0], velocity_m_s: [0.0, 3.0], offset_m: [0.0, -20.0]}
      - {name: north1_f7, role: follower, position_m: [-80.0, -320.0], velocity_m_s: [0.0, 3.0], offset_m: [-10.0, -20.0]}
  - name: north2
    goal_m: [0.0, 200.0]
    altitude_m: 20
    topology: complete
    vehicles:
      - {name: north2_leader, role: leader, position_m: [0.0, -300.0], velocity_m_s: [0.0, 3.0]}
      - {name: north2_f1, role: follower, position_m: [10.0, -300.0], velocity_m_s: [0.0, 3.0], offset_m: [10.0, 0.0]}
      - {name: north2_f2, role: follower, position_m: [-10.0, -300.0], velocity_m_s: [0.0, 3.0], offset_m: [-10.0, 0.0]}
      - {name: north2_f3, role: follower, position_m: [5.0, -310.0], velocity_m_s: [0.0, 3.0], offset_m: [5.0, -10.0]}
      - {name: north2_f4, role: follower, position_m: [-5.0, -310.0], velocity_m_s: [0.0, 3.0], offset_m: [-5.0, -10.0]}
      - {name: north2_f5, role: follower, position_m: [10.0, -320.0], velocity_m_s: [0.0, 3.0], offset_m: [10.0, -20.0]}
      - {name: north2_f6, role: follower, position_m: [0.0, -320.0], velocity_m_s: [0.0, 3.0], offset_m: [0.0, -20.0]}
      - {name: north2_f7, role: follower, position_m: [-10.0, -320.0], velocity_m_s: [0.0, 3.0], offset_m: [-10.0, -20.0]}
  - name: north3
    goal_m: [70.0, 200.0]
    altitude_m: 20
    topology: complete
    vehicles:
      - {name: north3_leader, role: leader, position_m: [70.0, -300.0], velocity_m_s: [0.0, 3.0]}
      - {name: north3_f1, role: follower, position_m: [80.0, -300.0], velocity_m_s: [0.0, 3.0], offset_m: [10.0, 0.0]}
      - {name: north3_f2, role: follower, position_m: [60.0, -300.0], velocity_m_s: [0.0, 3.0], offset_m: [-10.0, 0.0]}
      - {name: north3_f3, role: follower, position_m: [75.0, -310.0], velocity_m_s: [0.0, 3.0], offset_m: [5.0, -10.0]}
      - {name: north3_f4, role: follower, position_m: [65.0, -310.0], velocity_m_s: [0.0, 3.0], offset_m: [-5.0, -10.0]}
      - {name: north3_f5, role: follower, position_m: [80.0, -320.0], velocity_m_s: [0.0, 3.0], offset_m: [10.0, -20.0]}
      - {name: north3_f6, role: follower, position_m: [70.0, -320.0], velocity_m_s: [0.0, 3.0], offset_m: [0.0, -20.0]}
      - {name: north3_f7, role: follower, position_m: [60.0, -320.0], velocity_m_s: [0.0, 3.0], offset_m: [-10.0, -20.0]}
  - name: south1
    goal_m: [-35.0, -200.0]
    altitude_m: 20
    topology: complete
    vehicles:
      - {name: south1_leader, role: leader, position_m: [-35.0, 300.0], velocity_m_s: [0.0, -3.0]}
      - {name: south1_f1, role: follower, position_m: [-45.0, 300.0], velocity_m_s: [0.0, -3.0], offset_m: [-10.0, 0.0]}
      - {name: south1_f2, role: follower, position_m: [-25.0, 300.0], velocity_m_s: [0.0, -3.0], offset_m: [10.0, 0.0]}
      - {name: south1_f3, role: follower, position_m: [-40.0, 310.0], velocity_m_s: [0.0, -3.0], offset_m: [-5.0, 10.0]}
      - {name: south1_f4, role: follower, position_m: [-30.0, 310.0], velocity_m_s: [0.0, -3.0], offset_m: [5.0, 10.0]}
      - {name: south1_f5, role: follower, position_m: [-45.0, 320.0], velocity_m_s: [0.0, -3.0], offset_m: [-10.0, 20.0]}
      - {name: south1_f6, role: follower, position_m: [-35.0, 320.0], velocity_m_s: [0.0, -3.0], offset_m: [0.0, 20.0]}
      - {name: south1_f7, role: follower, position_m: [-25.0, 320.0], velocity_m_s: [0.0, -3.0], offset_m: [10.0, 20.0]}
  - name: south2
    goal_m: [35.0, -200.0]
    altitude_m: 20
    topology: complete
    vehicles:
      - {name: south2_leader, role: leader, position_m: [35.0, 300.0], velocity_m_s: [0.0, -3.0]}
      - {name: south2_f1, role: follower, position_m: [25.0, 300.0], velocity_m_s: [0.0, -3.0], offset_m: [-10.0, 0.0]}
      - {name: south2_f2, role: follower, position_m: [45.0, 300.0], velocity_m_s: [0.0, -3.0], offset_m: [10.0, 0.0]}
      - {name: south2_f3, role: follower, position_m: [30.0, 310.0], velocity_m_s: [0.0, -3.0], offset_m: [-5.0, 10.0]}
      - {name: south2_f4, role: follower, position_m: [40.0, 310.0], velocity_m_s: [0.0, -3.0], offset_m: [5.0, 10.0]}
      - {name: south2_f5, role: follower, position_m: [25.0, 320.0], velocity_m_s: [0.0, -3.0], offset_m: [-10.0, 20.0]}
      - {name: south2_f6, role: follower, position_m: [35.0, 320.0], velocity_m_s: [0.0, -3.0], offset_m: [0.0, 20.0]}
      - {name: south2_f7, role: follower, position_m: [45.0, 320.0], velocity_m_s: [0.0, -3.0], offset_m: [10.0, 20.0]}
  - name: south3
    goal_m: [105.0, -200.0]
    altitude_m: 20
    topology: complete
    vehicles:
      - {name: south3_leader, role: leader, position_m: [105.0, 300.0], velocity_m_s: [0.0, -3.0]}
      - {name: south3_f1, role: follower, position_m: [95.0, 300.0], velocity_m_s: [0.0, -3.0], offset_m: [-10.0, 0.0]}
      - {name: south3_f2, role: follower, position_m: [115.0, 300.0], velocity_m_s: [0.0, -3.0], offset_m: [10.0, 0.0]}
      - {name: south3_f3, role: follower, position_m: [100.0, 310.0], velocity_m_s: [0.0, -3.0], offset_m: [-5.0, 10.0]}
      - {name: south3_f4, role: follower, position_m: [110.0, 310.0], velocity_m_s: [0.0, -3.0], offset_m: [5.0, 10.0]}
      - {name: south3_f5, role: follower, position_m: [95.0, 320.0], velocity_m_s: [0.0, -3.0], offset_m: [-10.0, 20.0]}
      - {name: south3_f6, role: follower, position_m: [105.0, 320.0], velocity_m_s: [0.0, -3.0], offset_m: [0.0, 20.0]}
      - {name: south3_f7, role: follower, position_m: [115.0, 320.0], velocity_m_s: [0.0, -3.0], offset_m: [10.0, 20.0]}
