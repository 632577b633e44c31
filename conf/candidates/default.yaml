# Parameters of stages/candidates.py: K Shadow Hand grasps by annealed force-closure energy
# minimisation (DexGraspNet's method) and their validation in MuJoCo.
num_candidates: 50          # K, the paper's setting
seed: 0                     # seeds initialisation (its claw and section-wrap streams too), the object's
                            # surface samples, contact switching and Metropolis acceptance
device: cpu                 # cpu | cuda (cuda falls back to cpu, with a warning, without a GPU)
torch_threads: 1            # batch 50 is too small to gain from threads on 2 shared cores

object:
  n_points: 6000            # surface samples for distances and normals (~1.5 mm apart on a cup)
  # capsules (a rolled rim's bead: the asset's ring of capsules, 1-1.5 mm radius) are sampled this
  # many times denser on top of n_points. At 1 a 1 mm bead's nearest sample to a pad on its
  # equator lies 0.8-2 mm away on its underside, and the pad's distance and normal come from it
  # (plastic cup: nearest-sample normals 20 deg off the bead's in the median, 120 deg at the 90th
  # percentile; at 8, 6 and 28 deg). Measured at 8 (K = 50, +30% optimiser time): validated plastic
  # cup 26 (rim 8), paper cup 23 (rim 11); the stability benchmark (cups, seeds 0-2) got no better:
  # the top 5 by U held 70% of the time (80% at 1), 'held' no longer correlated with the planned
  # epsilon (median -0.13; +0.20 at 1), ours a rim grasp in 3 of the 6 runs as at 1, but not the same
  # runs (paper cup seeds 1 and 2, plastic cup seed 0; at 1 the three paper-cup seeds)
  capsule_density: 1.0
  n_pen_points: 3000        # probed against the hand's geoms: ~2 mm apart, a 8 mm fingertip capsule
                            # sinks s^2 / 8r = 0.07 mm between them; half the cost of all 6000
                            # (measured on paper_cup: 24/50 passed in 31 s of optimisation, 6000: 20/50 in 48 s)
  # collision-model samples whose face meets another geom of the object within this distance along
  # its normal are seams inside the wall (faces between stacked ring bands), not surface: dropped
  seam_m: 0.001
  # contact normals: Gaussian mean of the normal_neighbours nearest samples' normals over this
  # width, so that E_fc's force balance has a gradient (0 = the nearest sample's normal, piecewise constant)
  normal_smoothing_m: 0.003
  normal_neighbours: 8
  # samples drawn per one kept: the seam and overlap test drops those inside a neighbouring geom
  # (ring bands overlap); fewer than n_points left is logged
  oversample: 2.0
  pen_bound_m: 0.004        # slack of the bounding-sphere pre-filter on penetration pairs; at link
                            # ends and box corners it also caps the clearance enforced (grasp_energy.penetration_energy)
  clearance_m: 0.0015       # E_pen keeps the surface this far off the contact links' geoms ...
  link_clearance_m: 0.005   # ... and this far off every other link (no unplanned contacts)

contacts:
  # Contact slots: each slot takes one candidate point on one of the listed fingers; slots with one
  # finger each force that finger into contact. Thumb + three distinct fingers (DESIGN §5: failing
  # grasps used fewer distinct fingers and rarely the thumb). Measured on paper_cup (K = 50):
  # tripod th/ff/mf 16 passed, + ring or little 20, all five 16 -- a fourth finger resists the
  # rotation about the thumb-fingers line that a tripod pinch leaves to friction.
  slots: [["th"], ["ff"], ["mf"], ["rf", "lf"]]

energy:
  # Weights of E = w_fc E_fc + w_dis E_dis + w_pen E_pen + w_self E_self + w_joint E_joint
  # + w_table E_table (DexGraspNet: w_dis 100, w_pen 100, w_spen 10, w_joints 1; distances in m).
  w_fc: 1.0
  # torques in E_fc are divided by this length; null = the object's bounding radius, so a torque
  # imbalance at the object's own scale counts like a force imbalance (DexGraspNet divides by 1 m,
  # which on a 5 cm cup leaves torques almost free: grasps then twist the object out at release)
  fc_torque_length_m: null
  # contact normal forces E_fc may choose, as shares of their mean (DexGraspNet: all 1); measured
  # on paper_cup: a thumb against three fingers cannot balance unit forces (E_fc >= 4)
  fc_force_share: [0.5, 2.0]
  w_dis: 100.0
  w_pen: 100.0
  w_self: 10.0
  w_joint: 1.0
  w_table: 100.0             # hand keypoints below the plane z = 0 (the object's base, where it stands in use; the validation has no table)

init:
  # Hand placed around the object's convex hull, palm facing it (DexGraspNet's hull start), the
  # approach spread over the object: from above (rims) and from the side at uniform heights.
  top_fraction: 0.5          # share of hands coming from above (palm down); the rest from the side
  gap_m: [0.01, 0.03]        # distance of the palm point from the hull along the approach, uniform
  top_gap_m: [0.03, 0.06]    # the same from above (lower, the fingers lie on the rim and press it
                             # into the table instead of pinching it)
  # point on the palm surface, between its centre and the knuckles, in the hand root frame (the
  # palm box C_palm0 spans x -0.021..0.043, its face is y = -0.011, z 0.023..0.121)
  palm_point_m: [0.011, -0.011, 0.09]
  side_margin_m: 0.01        # side approaches at heights within the hull's height less this margin
  top_jitter_m: 0.01         # top approaches: palm point offset sideways from the axis, up to this
  thumb_up_below_m: 0.06     # side hands whose palm point starts lower than this keep the thumb up
  jitter_tilt_deg: 15.0      # approach direction tilted by up to this (uniform cone)
  roll_jitter_deg: 30.0      # side grasps: roll about the approach within this of thumb up/down
  theta_mu_rad:              # open pre-grasp, JOINT_NAMES order (each J0 is recoupled from its J1): fingers
    [0.0, 0.0,               # nearly straight, thumb rotated into opposition but lifted off the
     0.0, 0.1, 0.1, 0.11,    # palm, so that a palm at the hull gap starts free of the object
     0.0, 0.1, 0.1, 0.11,
     0.0, 0.1, 0.1, 0.11,
     0.0, 0.0, 0.1, 0.1, 0.11,
     0.9, 0.2, 0.0, 0.0, 0.0]
  # rim pinch template: this share of the top hands that are not top sections pinch the rim,
  # thumb inside, fingers outside (with top_section_fraction 1.0 there are none)
  pinch_fraction: 0.9
  rim_depth_m: [0.002, 0.012]  # pinch point this far below the hull's top, uniform (bead to upper wall)
  rim_inset_m: 0.0005        # ... and this far inside the hull's outer edge (mid-wall)
  pinch_theta_rad:           # JOINT_NAMES order: fingers curled (J3 0, J2/J1 0.6), thumb opposed
    [0.0, 0.0,               # (THJ4 toward the palm, THJ3 flexed, THJ1 0.3) so that its tip
     0.0, 0.6, 0.6, 0.69,    # faces the first and middle finger pads ~3 cm apart
     0.0, 0.6, 0.6, 0.69,
     0.0, 0.6, 0.6, 0.69,
     0.0, 0.0, 0.6, 0.6, 0.69,
     1.0, 1.0, 0.0, 0.3, 0.0]
  # section pinch templates: this share of the side hands pinch a horizontal section of the
  # object across its axis, with one of these pre-shapes wherever the section fits its opening
  # (from the radius profile: 2 r under the opening less stem_clearance_m per side), pinch point
  # on the axis: the narrow rim pinch (3.1 cm: stems) and a wide one (9.7 cm between the thumb and
  # the first/middle finger pads, pads facing within 19 deg: cup walls, bowls)
  section_fraction: 0.9
  section_pinch_theta_rad:
    - ${candidates.init.pinch_theta_rad}
    - [0.0, 0.0,
       0.0, 0.0, 0.6, 0.69,
       0.0, 0.0, 0.6, 0.69,
       0.0, 0.0, 0.6, 0.69,
       0.0, 0.0, 0.0, 0.6, 0.69,
       0.7, 1.0, 0.0, 0.4, 0.0]
  # top section pinches: this share of the top hands (replacing rim pinches) pinch across the
  # object's top, palm down over it, with a section pre-shape whose pad opening spans it: the thumb
  # pad on one side of the rim, the finger pads on the other, all at one height. Measured (K = 50,
  # seed 0, at 0.5 and without claws, session 8): paper cup 25 passed (0: 22), plastic cup 24 (0: 23)
  top_section_fraction: 1.0   # 1.0: every top hand is a top section (claws, below)
  top_section_depth_m: [0.0005, 0.003]  # the pads' centre this far below the hull's top (a rim bead's side)
  # rim claws (candidates._rim_claw): this share of the top sections bends the straight finger row
  # round the rim. Damped least-squares steps of the finger joints and the hand's translation put
  # each slot's pad point (the finger's candidate nearest its tip site, claw_facing_weight x its
  # distance to the rim breaking ties toward the rim) on the hull's outline at the equator of the
  # bead the asset fitted (physics.json rim_bead, + claw_bead_offset_m; without one claw_depth_m
  # under the top), claw_gap_m outside it; neighbours
  # claw_spacing_m apart round the rim, the thumb opposite their middle. Then a descent on E_pen +
  # E_self + E_joint + E_table + claw_weight x the pads' distance to those points backs the
  # phalanges out of the rim; optimise's refine / settle / clear steps follow (no annealing).
  # With both fractions at 1.0 the top sections are all claws (the thumb-inside rim pinches they
  # replace scored epsilon 0.000-0.013: one wall pinched, no resistance to tipping about the rim).
  # Measured (K = 50, seed 0, hand coupling with its tendon slack): validated paper cup 22 (rim 10,
  # wall 12; off: 32, rim 12), plastic cup 25 (rim 10, wall 15; off: 22, no rim). At lambda 0.3 the
  # lambda filter leaves only grasps that touch nothing but the rim: both cups get a rim pick, held
  # (off: the paper cup's drops, the plastic cup has none). At lambda 0.7 the claws with the best
  # epsilon also press the wall with their middle phalanges in the validation's squeeze (paper cup
  # seeds 1 and 2: 0.1-0.2 N at z 80-84 mm; they hold in the grip), so select calls them wall
  # grasps (select.contacts.include_squeeze). With U's stability on the planned contacts
  # (select.utility.stability.contacts: executed, which is planned on the cups) the best rim-only
  # grasp ranks 5th (paper cup: ours) and 17th (plastic cup) by U
  claw_fraction: 1.0
  claw_bead_offset_m: [-0.0003, 0.0003]  # the pads' height about the equator of the rim bead the asset fitted (physics.json rim_bead)
  claw_depth_m: [0.0012, 0.0018]   # without a fitted bead: the pads this far under the top
  claw_gap_m: 0.001
  claw_spacing_m: 0.03       # 0.02: the fingers span 57 deg of an 80 mm rim, and no rim grasp reached the top M
  claw_facing_weight: 0.01
  claw_iterations: 10
  claw_damping: 1.0e-5       # DLS damping of the IK step, m^2
  claw_descent_iterations: 150
  claw_step: 0.003           # RMSProp step of the descent (optimiser.mu, eps, bias_correction)
  claw_weight: 100.0         # per metre of pad-to-target distance, against E_pen's w_pen
  # Upright claws. claw_upright_weight: per sin^2 of each contact link's lean from vertical in its
  # radial plane (candidates.claw_lean), in the claw descent; claw_upright_fraction: the share of
  # the claws that get it (a draw of the claw stream after the others, so the rest stay as they
  # were). An upright link's straight side touches a round bead at its equator whatever its
  # height, with a horizontal normal, so the squeeze does not push it off; a leaning one slides off
  # unless its lean is inside the friction cone (atan mu = 14 deg for PET). Off (fraction 0) by
  # default. Measured (bench_stability_vs_grip, nominal, seeds 0-2; README "upright claws"):
  # fraction 1 (the validated claws' median lean 19 -> 11 deg, plastic cup seed 0): rim grasps
  # succeed far more often (paper cup 21 of 24 approachable, plastic cup held 16 of 19), but
  # their planned epsilon falls (horizontal normals at one height), no rim claw reaches the paper
  # cup's top 5 by U and ours there is a wall grasp at all three seeds; fraction 0.5: ours is a
  # rim grasp at 4 of 6 runs (3 at 0), held 6 of 6 (5), without a violation 3 of 6 (3), but the
  # paper cup's seed-0 rim pick is lost and every plastic rim pick has a violation
  claw_upright_weight: 1000.0
  claw_upright_fraction: 0.0  # the share of the claws stood upright (own draw of the claw stream)
  profile_samples: 20000     # surface samples of the radius profile
  profile_bin_m: 0.005       # height bins of the radius profile
  stem_clearance_m: 0.005    # a pinched section leaves at least this between it and each pad
  stem_margin_m: 0.01        # section pinches at least this far from the object's bottom and top
  # enveloping (power) grasps for heavy objects: this share of all hands (side and top) starts
  # open with the palm on the hull and is closed and seated in MuJoCo (candidates.seat_wraps,
  # settings under wrap:) instead of optimised. Under the validation's push (its weight, at its
  # centre of mass) the 163 g goblet moves 2-3.5 cm in every fingertip grasp (the MJCF's
  # 1 N m/rad finger and 5 N m/rad wrist servos yield: 0/50 validated), 1-6 mm seated against
  # the palm. A closing hand flings a cup of a few grams instead (paper cup, 7 g: 0 of 16 side
  # wraps held), whose weight fingertip grasps carry: objects lighter than wrap_min_weight_n get
  # none (the cups weigh 0.02-0.07 N, the goblet 1.6 N). The hull point meets the palm
  # wrap_palm_along_m from palm_point_m toward the knuckles (the fingers then reach round the
  # object, or over its top edge), wrap_gap_m off it along the palm normal
  wrap_min_weight_n: 0.5
  wrap_fraction: 1.0
  wrap_palm_along_m: [0.03, 0.05]
  wrap_gap_m: 0.0
  # section wraps: this share of the side wraps (own seeded stream) centres the open finger stack
  # (first to little fingertip) on the middle of the object's thin band -- the sections the rim
  # pinch spans (thin_heights: a goblet's stem) -- within +-wrap_section_jitter_m: a fist round
  # the stem instead of a hand on the body above it. Raised off the table like every wrap: on the
  # goblet the thumb-down ones (thumb ~9 cm below the stack) end with the thumb on the foot
  wrap_section_fraction: 0.5
  wrap_section_jitter_m: 0.005
  theta_sigma_rad: 0.15      # Gaussian joint jitter, clipped to the joint limits
  wrist_sigma_rad: 0.05      # smaller jitter for WRJ1, WRJ0

optimiser:
  # DexGraspNet's annealing (MALA-like): RMSProp-normalised gradient steps, contact switching and a
  # Metropolis test at a falling temperature. DexGraspNet: 6000 iterations, step 0.005,
  # T0 18, decay 0.95 every 30 steps (step every 50), switch 0.5, mu 0.98.
  iterations: 300             # measured on paper_cup: 300 + 100 refine 16/50 passed, 400 + 200 15/50
  step_size: 0.005
  stepsize_period: 7          # step decays 0.95 every 7: x0.11 after 300 (DexGraspNet: 50 over 6000)
  starting_temperature: 18.0
  temperature_decay: 0.95
  annealing_period: 4         # 300 iterations end at T ~ 0.4 (DexGraspNet: 30 over 6000)
  switch_possibility: 0.2     # per slot per step (DexGraspNet 0.5 over 7.5x more steps)
  mu: 0.98
  # RMSProp's running mean divided by 1 - mu^(i+1) (Adam's bias correction), so the first steps are
  # step_size, not 7x it (DexGraspNet: none). Measured (K = 50, seed 0): plastic cup 18 -> 25
  # passed, paper cup 24 -> 24
  bias_correction: true
  eps: 1.0e-6
  # then a descent-only phase with the contacts fixed and E_dis sharpened (contacts onto the surface)
  refine_iterations: 100
  refine_step_size: 0.002     # decays like step_size
  refine_dis_factor: 5.0      # w_dis multiplied by this in the refinement
  # last: each slot's candidate nearest the surface, then finger joints + hand translation (damped
  # least squares, backtracking) put every contact on the surface; a step is kept only if the
  # worst contact gets closer and the hand's penetration stays off
  settle_iterations: 8
  settle_gap_m: 0.0005        # contact points aimed this far outside the surface
  settle_damping: 1.0e-5      # Levenberg-Marquardt damping, m^2
  settle_max_penetration_m: 0.0005  # deepest hand-object penetration allowed (or the prior one)
  settle_step_scales: [1.0, 0.5, 0.25, 0.125]  # backtracking line search, shares of the step
  # then the hand is backed out where MuJoCo's collision (the validation's) finds it deeper than
  # this inside the object: the optimiser's samples cover a cup at one per ~15 mm^2, and a fingertip
  # settled onto a ring of boxes between them sat up to 1.5 mm inside (paper cup, seed 0)
  clear_iterations: 10
  clear_max_penetration_m: 0.0002

wrap:
  # the auto-grasp of the enveloping starts (candidates.seat_wraps), in the validation scene: the
  # open hand comes in along its palm normal, the finger servos close toward closed_theta_rad
  # (each finger stops where the object stops it) with the object welded, then the weld is off
  # and the object seats in the hand; the candidate is the hand relative to the seated object, and
  # the validation's squeeze closes the same servos again from there
  approach_m: 0.03           # start this far back along the palm normal ...
  approach_s: 0.15           # ... reaching the start pose after this (s)
  close_s: 0.3               # targets ramp open -> closed over this, after the approach
  hold_s: 0.5                # weld on until this time (s) ...
  seat_s: 1.1                # ... the object free in the hand until this one
  # its weight on (x g along -z, the object's up) while it seats: the grip lifts it so; seated
  # without it, a goblet's top wrap shifted 16 mm in the hand when lifted (grip's 10 mm slip bar)
  seat_gravity: 1.0
  # JOINT_NAMES order (the wrist keeps the start's): fingers' J2 and J1 1.5 (J0 follows its
  # tendon), thumb opposed (THJ4 0.8) and flexed round the object. Measured on the goblet (the same
  # 24 starts, seeds 0 / 1): fingers 1.2 / 1.3 with the thumb at THJ4 1.0: 8 / 8 held; this: 16 / 9
  closed_theta_rad:
    [0.0, 0.0,
     0.0, 1.5, 1.5, 1.71,
     0.0, 1.5, 1.5, 1.71,
     0.0, 1.5, 1.5, 1.71,
     0.0, 0.0, 1.5, 1.5, 1.71,
     0.8, 1.0, 0.0, 0.3, -0.2]

validation:
  # MuJoCo protocol (issue 5), written to protocol.json.
  sim:
    timestep_s: 0.002
    cone: elliptic
    impratio: 10.0
    # MuJoCo's speculative contacts (against tunnelling) off: they cost 70-80% of the validation and
    # changed no verdict. Measured (seed 0, the stored candidates re-validated): the same passing
    # grasps on all three objects; validation 30 -> 9.6 s (paper cup), 29 -> 9.2 s (plastic cup),
    # 70 -> 14 s (goblet, whose wraps are seated in this model too: optimise 23 -> 3 s); the deepest
    # hand-object penetration during the protocol of every validated grasp identical either way
    # (median 0.20 / 0.34 / 0.13 mm). The fingers close at <= 4 cm/s (0.08 mm a step) against 2 mm
    # collision walls; only an object already lost moves faster
    speculative: false
    table: false             # no table: the object floats, held by the weld until released
    torsional_friction: 0.005
    rolling_friction: 0.0
    table_friction: 0.5
    solref: [0.004, 1.0]     # time constant >= 2x the timestep (DESIGN §5)
    solimp: [0.95, 0.99, 0.001, 0.5, 2.0]
    # hand bodies not collided with the object: the forearm's mesh hull against hundreds of ring
    # boxes is 80% of a step; the optimiser keeps it off the object with its bounding box (E_pen)
    exclude_object_contacts: ["robot0:forearm"]
    memory_mb: 64            # MuJoCo arena per MjData (contacts + constraints)
  # the squeeze: contacts onto the surface, then each servo's target offset by J^T F / kp, F the
  # balanced normal forces E_fc chose (shares x the mean force below)
  backoff_m: 0.004           # the simulation starts with the fingers this far off their contacts
  squeeze_ramp_s: 0.1        # targets ramp from there to the reach over this time
  # closed-loop press (run every control_period_s from each finger's contact sensor while the weld
  # holds; from the release on the targets are frozen and the position servos hold the posture --
  # a force loop left running has no stiffness, and the released object drifts with it):
  # a guarded close until every finger touches, then each finger moves its contacts along -n by
  # press_gain_m_per_n x (its planned force - its force), at most press_rate_m_s, within
  # +-max_press_m of the plan
  grip_safety: 2.0           # mean force per contact: grip_safety x 2 m g / (mu S) (weight + disturbance)
  min_force_n: 0.5           # ... and at least this (above the force error of a contact 0.5 mm off)
  control_period_s: 0.02     # 50 Hz grip loop (10 steps of 2 ms)
  press_rate_m_s: 0.05       # 0 = the closed-loop press off (open-loop squeeze)
  press_gain_m_per_n: 0.003  # ~ a fingertip's compliance on its kp = 1 N m/rad servos (~3 mm/N)
  max_press_m: 0.03
  touch_fraction: 0.1        # guarded close: a finger has touched at this share of the target force
  press_probe_m: 0.01        # probe depth of the press direction's least-squares solve
  settle_s: 0.4              # squeeze held (object still welded) before the release
  # the object is welded to the world (equality weld object<->world, at its start pose) during
  # placement and squeeze, so the first finger to touch cannot push it away; the weld is switched
  # off after settle_s and nothing but the hand holds it from then on
  hold_solref: [0.004, 1.0]  # the weld's time constant (s) and damping ratio: stiff (2x timestep)
  release_s: 0.1             # released, no disturbance yet: judged too (the object must stay)
  squeeze_iterations: 10     # damped least-squares steps solving the squeeze targets
  # the hand-object contacts carrying force at the end of the held squeeze, strongest first, are
  # kept (candidates.npz squeeze_contact_*): select scores force closure on them. Measured (seed
  # 0): cups 5-14 a grasp, goblet wraps 9-21 (palm and phalanges)
  squeeze_contacts_max: 32
  squeeze_damping: 0.001     # Levenberg-Marquardt damping, m^2
  # then a force = the object's weight (m g, gravity itself off: DexGraspNet's simulator test)
  # along each direction in turn; displacement (of the centre of mass: a cup's frame origin is its
  # base, centimetres from a grip on the rim) and rotation are measured from the released pose
  disturbance_directions: [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]
  disturbance_s: 1.0
  gravity_m_s2: 9.81         # g of the disturbance force m g (the simulation has no gravity)
  max_displacement_m: 0.02
  max_rotation_deg: 15.0
  max_penetration_m: 0.002   # initial hand-object penetration
  threads: 2

report:
  best_count: 4              # grasps drawn in best.png
