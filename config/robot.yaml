# The LEGO NXT the robot role drives (gridnav robot --backend nxt --config FILE).
# Every key is optional; these are the defaults. `gridnav calibrate` rewrites
# the thresholds for your robot, light and arena.
ports:
  left_wheel: B        # motor ports A, B, C
  right_wheel: C
  sonar_mount: A
  light: 3             # sensor ports 1-4
  ultrasonic: 4
geometry:
  wheel_radius_m: 0.028
  axle_track_m: 0.12   # between the wheels' contact points
  light_offset_m: 0.07 # light sensor ahead of the axle
gears:
  wheel_ratio: 1.0     # motor turns per wheel turn
  mount_ratio: 1.0     # motor turns per sonar-mount turn
  left_sign: 1         # -1 where a motor is mounted the other way round
  right_sign: 1
  mount_sign: 1
thresholds:
  line_level: 48       # light [%]: white above, green below
  cone_distance_cm: 40 # sonar: a cone in the next cell reads below this
  line_count: true     # the brick's firmware counts the light's changes (its own 45 %
                       # threshold between green and white): no line passes unseen
polling:
  tacho_hz: 50         # wheel and mount tachos, at most (a link's own pace is slower)
mount:                 # the sonar head on its flexible coupling: how it rings (the scans'
                       # settle times follow from these; see docs/simulator-and-motion.md)
  mount_spring_hz: 3.0 # its ringing frequency
  mount_damping: 0.12  # damping ratio (an amplitude decays by e in 1/(2 pi hz damping) s)
  mount_arm_m: 0.1     # moment of inertia / (mass x offset of its centre from the axis)
brick:
  edge_program: auto   # download and run gridnav's program on the brick, which notes each
                       # line crossed with the wheels' counts then, and starts both wheels
                       # of a move at once: auto where the link's round trip is slow
                       # (Bluetooth), or true, false (docs/nxt-hardware.md)
