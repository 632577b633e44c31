# Parameters of stages/grip.py: pre-grasp, approach, adaptive impedance grip, lift and hold
# (paper §III-E, Exp. 2, Tables III-IV; DESIGN §3 and §6). Every condition uses all of these
# unchanged: only grip.condition (and the task's lambda) differs between the paper's conditions.

grasp: ours                # which pick of selection.json to execute: ours | baseline
condition: adaptive        # adaptive | nominal | under | over (DESIGN §6)

targets:
  nominal_force_n: 0.5     # nominal: the force-map-blind setpoint of every finger through K_base (DESIGN §6)
  under_factor: 0.3        # under-stiffness = 0.3 K_base, blind to the map (paper Exp. 2)
  over_factor: 2.0         # over-stiffness = 2.0 K_base, blind to the map (paper Exp. 2)
  adaptive_share_cap: 0.9  # adaptive target = min(lambda, cap) * F*_k (DESIGN §6: about lambda F*, a
                           # little under it at lambda = 1, so that "firmly" never crosses the bound;
                           # every lambda >= cap grips at cap * F*, wraps' servo factor too):
                           # stick-slip on the ring colliders gives peaks ~8% over the set force (plastic
                           # cup, lambda 1: 0.438 N against 0.403 N at 0.95, a violation of its 0.424 N wall)
  balance_share: [0.5, 2.0]  # adaptive: each grip finger's normal force within these multiples of the
                           # grip fingers' mean, chosen to balance force and torque on the free
                           # object (grip.balance_weights): the least loaded presses >= 1/4 of the most
                           # (at 1/8 a barely loaded finger lost and regained contact with a jolt)
  rebalance_on_contact: true  # adaptive: balance weights redone from MuJoCo's contact points and normals,
                             # not the plan's (grip.rebalanced), each time the touching grip fingers grow
                             # to a larger set of at least rebalance_min_fingers (or all of them)
  rebalance_min_fingers: 3   # two touching fingers, often both on one side while the others still
                             # close, say nothing about the balance
  force_limit_fraction: 0.8  # share of the finger's own force limit (joint torque limits through its
                             # Jacobian) a normal-force target may use; the rest is left for
                             # tangential holding. A target above it is clipped: saturated = true

impedance:                 # M dx'' + D dx' + K dx = f - f_des per finger (paper eq. 8-10)
  gamma: 1.0               # gamma_n in k = gamma * F_tar / delta_max
  delta_max_m: 0.005       # delta_n,max: the normal set-point depth at which k produces F_tar
  zeta: 1.0                # zeta_n in d = 2 zeta sqrt(m k) (m = the finger's own apparent mass along n)
  tangential_stiffness_n_per_m: 100.0  # holds the fingertip on its contact point tangentially
  tangential_zeta: 1.0     # damping ratio of the tangential axes
  integral_time_s: 0.15    # closed-loop force correction: the set-point depth integrates
                           # (f_ref - f) / (K * integral_time_s); slower than the impedance transient
  depth_limit_factor: 3.0  # |set-point depth| <= factor * delta_max / gamma, i.e. k * depth <= 3 F_tar
                           # (anti-windup; the depth also stops growing while the finger has no contact).
                           # The finger's stiffness in contact is well under k (posture servos, the
                           # opposing fingers' give): at 1.5 the integral hit the cap with fingers 30-50%
                           # under F_tar (plastic cup margins 1.84 / 1.52 at lambda 0.7 / 1; 3: 1.50 / 1.04)
  ramp_s: 0.4              # after first contact the force reference ramps to F_tar (smoothstep)
  posture_kp_nm_per_rad: 0.02   # weak joint servos towards the least-squares IK of the Cartesian target
  posture_kv_nms_per_rad: 0.002
  ik_damping_m: 0.005      # damped least squares: J^T (J J^T + mu^2 I)^-1 dx

approach:                  # pre-grasp s_0 -> s_T (paper §III-E.1)
  planner: straight-line-with-retreat   # collision-checked with MuJoCo mj_collision
  directions: [contacts, radial, down]   # approach axes tried in order (grip.approach_axes): palm ->
                           # planned contacts, horizontally towards the cup axis, straight down
  retreat_m: [0.06, 0.10, 0.15]   # pre-grasp distances along the palm approach axis, tried in order
  backoff_fractions: [1.0, 2.0, 3.0]  # tried first, for a grasp from the validation's plan: fingers
                           # opened by this many times its squeeze motion (grasp -> squeeze target) backwards
  open_fractions: [1.0, 0.6, 0.3, 0.0]  # then finger opening of theta_open (1 = flat fingers)
  samples: 25              # configurations checked along each straight line
  clearance_m: 0.0015      # a pick without a plan: its grip fingertips stop this far before their
                           # contact (along -n); a planned grasp keeps its validated posture
  collision_tolerance_m: 0.0005   # a hand-object/table contact deeper than this is a collision
  # a pick whose best path passes deeper than this into the object or table is not run (grip.json
  # feasible: false, with the depth): the hand would be driven through it, and MuJoCo's contact
  # impulse would read as grip force (seen: 44.7 kN, goblet at candidates.seed=1, 5.3 mm deep).
  # The validation's own bar on a grasp's start penetration
  max_penetration_m: 0.002
  ik_iterations: 30        # damped least-squares iterations for the pre-contact finger posture
  duration_s: 2.0          # s_0 -> s_T, minimum-jerk time scaling; at 0.6 s the fingers' servos
                           # (kp = 1) lag the checked path and a thumb knocked the 2 g plastic cup away
  pd_rate_hz: 60           # joint-space PD target rate during the approach (paper: 60 Hz)
  kp_nm_per_rad: 1.0       # the MJCF's own servo gain (robot.xml: kp = 1)
  kv_nms_per_rad: 0.02     # servo damping (implicit)
  settle_s: 0.1            # physics before the approach starts (object settles on the table)

control_rate_hz: 100       # grip controller, contact state and logging rate (one MCAP message per tick)
closing:                   # guarded move of each grip finger from its pre-contact posture (squeeze phase)
  speed_m_s: 0.002         # the closing point advances along the planned inward normal at this speed;
                           # the MJCF's own joint servos follow it. Slow because the fingertip's
                           # reflected inertia (joint armature) is ~0.1-0.4 kg: stopping it at
                           # v is an impact that scales with v (test rig, 0.37 kg: 0.49 N peak at 5 mm/s,
                           # 0.22 N at 2 mm/s against a 0.2 N target)
  travel_m: 0.025          # and at most this far (the planned contact lies ~clearance_m ahead)
  timeout_s: 6.0           # the force ramp starts when every grip finger touches, at the latest this
                           # long into the squeeze (fingers still closing keep closing); the validated
                           # grasps' contacts lie up to ~10 mm short of the surface: 5 s at speed_m_s
touch:
  force_n: 0.005           # f_ref of a finger that touches while others are still closing: a light
                           # touch, so the first finger does not push the object before it is enclosed
wrap:
  # an enveloping grasp (candidates.seat_wraps: palm and phalanges carry it) is gripped as it was
  # seated: every finger's joint servos ramp toward its closing targets over this (s), at the
  # condition's gain (grip.wrap_servo_gains); the Cartesian fingertip impedance is for pad grasps
  close_s: 0.3
squeeze:
  settle_s: 0.5            # the lift starts this long after the force ramp (impedance.ramp_s) is done
  timeout_s: 7.5           # and at the latest this long into the squeeze: a backstop, since the ramp
                           # starts by closing.timeout_s and the lift follows by 6 + 0.4 + 0.5 = 6.9 s
lift:
  height_m: 0.05           # hand root raised this much (minimum jerk)
  duration_s: 0.8
hold_s: 3.0                # hold after the lift (paper: 3 s)

contact:
  min_force_n: 1.0e-4      # a finger-object contact counts from this normal force
  planned_tolerance_m: 0.012  # a pick without the validation's plan (no candidates.npz contacts):
                              # a finger grips when its tip site lies within this of its contact
                              # point (selection.json); with a plan every planned finger grips

held:
  slip_threshold_m: 0.01   # displacement of the object's centre of mass in the palm's frame from lift start to end of hold
  min_lift_fraction: 0.5   # and the object rose at least this fraction of lift.height_m
  safety_factor: 2.0       # SF in f_hold = m (g + a_lift) SF / (n mu)

violation_window_s: 0.02   # a finger violates when its force averaged over this window exceeds F*
near_limit_ratio: 0.8      # picture: green below, yellow up to 1, red above (paper Fig. 4)

sim:                       # MuJoCo settings (shadow_hand.grasp_scene_spec; DESIGN §5)
  timestep_s: 0.002        # 2 ms with elliptic cones + impratio 10 is what held cups here
  cone: elliptic
  impratio: 10.0
  integrator: implicitfast # implicit actuator damping: stiff impedance gains stay stable at 2 ms
  speculative: false       # speculative contacts cost 8x per step here (1.5 ms vs 0.18 ms); the hand
                           # moves <= 0.25 mm per step (closing 2 mm/s, lift peak 0.12 m/s) against
                           # 2 mm collision walls, so nothing tunnels without them
  gravity: true
  table: true
  torsional_friction: 0.005  # finger pads (condim 4)
  rolling_friction: 0.0
  table_friction: 0.5      # hand-table contacts; object-table contacts take the object's own friction
                           # (physics.json), as its geoms have the higher priority (shadow_hand.grasp_scene_spec)
  solref: [0.004, 1.0]     # hand-object contacts: time constant >= 2x the timestep, critical damping
  solimp: [0.95, 0.99, 0.001, 0.5, 2.0]
  root_weld_solref: [0.02, 1.0]   # the hand root is a free body welded to the mocap target
                           # (shadow_hand.weld_root_to_mocap): a mocap-driven hand has zero velocity
                           # for MuJoCo, so during the lift friction never saw the fingers move
                           # and they slid up the cup; MuJoCo's default weld softness
  exclude_object_contacts: ["robot0:forearm"]   # the forearm's mesh hull against hundreds of ring
                           # boxes dominated a step. Excluded, the pair is seen by neither the simulation
                           # nor the approach planner's mj_collision: at every validated grasp pose the
                           # forearm is >= 100 mm from the cups and >= 43 mm from the goblet (seed 0,
                           # mj_geomDistance); on the way in it is not checked

picture:
  dpi: 110
  object_points: 3000      # surface points drawn (subsampled deterministically)
  arrow_length_m: 0.03     # the largest force arrow
