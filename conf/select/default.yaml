# Parameters of stages/select.py: functional filter, baseline utility (GRaCE-like) and the
# force-map-aware re-ranking (paper §III-D.3-4, DESIGN §3 result.select, §6).

top_m: 5                    # M: candidates by U handed to the force-map re-ranking (paper Exp. 1)
# the grasps that would be the baseline or enter the pool are planned by the grip stage's approach
# planner (grip.approach, its scene with the table); one it cannot approach (its best straight line
# deeper than grip.approach.max_penetration_m into the object or table) is discarded and the next by
# U taken: the grip stage would refuse it (seen: goblet at candidates.seed=1, 5.3 mm through the bowl)
approach_check: true
delicate_lambda: 0.5        # "small lambda" (DESIGN §6): lambda <= this turns the interaction-mode filter on
# alpha in S_F = min_k F_k - alpha * Var_k(F_k), 1/N, the paper's safety vs. uniformity trade-off:
# here safety first, the spread breaking ties between grasps whose weakest contacts are alike. The maps span 0.3 N (plastic wall) to 1000 N (goblet stem), and one
# finger on a strong zone gives Var ~ 1e5 N^2: at 1e-3 that penalty (~100 N) outweighed the weakest
# contact itself and S_F chose grasps with every contact on the weak zone (seed 0, goblet: 67.48 N
# over 70.2 N; paper cup: 3.34 N over 3.65 N). At 1e-6 it is at most alpha F_max^2 / 4 = 0.25 N.
alpha_per_n: 1.0e-6

contacts:
  # A finger that holds a planned contact (candidates.npz contact_pos_m, its pad point 0.2-4.7 mm
  # off the mesh at the 5th-95th percentile, cups at seed 0) is a contact however far its pad is:
  # the grip presses it (select.planned_in_contact). Any other finger touches the object when its
  # tip site lies within this distance of the surface. The Shadow Hand tip sites sit 5-7 mm inside
  # the finger capsules (thumb 7-9 mm): 9.2 mm thumb radius plus ~3 mm for contacts on the pad a
  # little behind the site.
  tolerance_m: 0.012
  min_count: 1              # fewer fingertips on the surface than this: discarded
  # S_F, the zone and the lambda filter also take the contacts that pressed in the validation's
  # squeeze (candidates.npz squeeze_contact_*: MuJoCo's, palm and phalanges included), each located
  # on the map within squeeze_tolerance_m. The issue's fingertips alone (false) called a plastic-cup
  # rim claw "rim" while a finger also pressed the 0.32 N wall 6 mm lower, in the validation and
  # then in the grip (2 violations)
  include_squeeze: true
  squeeze_tolerance_m: 0.003  # a squeeze contact lies on the collision model, not 5-9 mm behind the
                              # surface like a tip site: measured <= 1.9 mm from the mesh (seed 0, all
                              # three objects, 1356 contacts); one farther off is not on this surface

functional:
  tau: 0.5                  # tau_F: keep a grasp when P(c_F | o, y) >= tau_F (paper eq. 3)
  # Geometric cues each action requires; P(c_F) is the product of their probabilities (none = 1).
  cues:
    pick_up: []                         # weakest: any validated grasp lifts the object
    pick_and_place: [opening_clear]     # keep the opening clear: no fingertip over or inside it
    hand_over: [free_band]              # leave a band of the body free for the receiver's hand
  opening:
    min_depth_m: 0.01       # a cavity this deep under the top (axis ray) makes the object open-topped
    top_band_m: 0.003       # vertices this far below the top (about a rolled rim bead) give the opening radius
    edge_m: 0.0035          # a tip site this far inside the opening's edge reaches into it (half a fingertip radius)
    scale_m: 0.001          # logistic width of "inside the opening cylinder", radially and vertically
  free_band:
    width_m: 0.045          # height the receiver's hand needs: about three adult finger widths
    scale_m: 0.005          # logistic width of the free-band test

utility:
  # U = 1 + sum_i 2^(N-i) prod_{c in level i} sigma(c); sigma(x) = logistic((x - offset) / scale).
  # Level 1 = stability, reachability, collision margin; level 2 = the functional criterion P(c_F).
  stability:
    # Ferrari-Canny epsilon of the contacts the grip stage will hold (select.utility_criteria):
    #   executed  an enveloping grasp's (candidates.npz wrap_target_rad, with planned contacts)
    #             contacts at the end of the validation's squeeze (squeeze_contact_*: MuJoCo's
    #             points and normals, palm and phalanges included), whose closing the grip replays
    #             with the joint servos; a fingertip grasp's planned contacts of the fingers that
    #             hold one, which the grip's pad impedance presses along their normals
    #   squeeze   every grasp's squeeze contacts; planned: every grasp's planned contacts
    # The cups' grasps are all fingertip grasps (executed = planned), the goblet's all enveloping
    # (executed = squeeze); the two epsilons differ in scale (squeeze ~2x), so a set mixing both
    # kinds would favour the enveloping ones. Measured (tests/benchmarks/bench_stability_vs_grip.py:
    # the nominal grip on each of the 118 approachable validated grasps of the cups at
    # candidates.seed 0-2; contacts located from the planned pad points, the grip pressing along the
    # map's normals): 'held' correlates with the planned epsilon (median of the 6 runs +0.20) and
    # hardly with the squeeze's (+0.04); the top M = 5 by U held 80% of the time with planned (median
    # 90%), 70% with squeeze; ours is a rim grasp in 3 of the 6 runs (every paper-cup seed), 0 with squeeze
    contacts: executed
    friction: 0.5           # nominal friction coefficient of the ranking's cone (a planner prior)
    cone_edges: 8           # friction-cone edges per contact in the grasp wrench space
    offset: 0.02            # Ferrari-Canny epsilon (torque / max object radius) at sigma = 0.5
    scale: 0.02
  reachability:
    # The hand root frame's axis that points from the wrist toward the fingers (the Shadow Hand
    # MJCF: forearm -> wrist -> palm -> fingers along +z). The arm comes from the opposite side.
    approach_axis: [0.0, 0.0, 1.0]
    max_approach_up: 0.26   # approach from the table side or above: axis z-component <= sin(15 deg)
    approach_scale: 0.1
    min_root_height_m: 0.02 # the wrist (hand root) must stay this far above the table (z = 0)
    root_height_scale_m: 0.01
  collision:
    fingertip_radius_m: 0.0092   # largest distal capsule radius (thumb): tip site to finger surface
    offset_m: -0.002        # clearance at sigma = 0.5: up to 2 mm of hand-object penetration tolerated
    scale_m: 0.001
