# The Shadow Dexterous Hand (stages/shadow_hand.py). The model itself (links, joints, limits,
# actuators, force ranges, collision geoms) comes unchanged from gymnasium-robotics' MJCF; this file
# holds only what the MJCF does not say: the floating base, the J0-J1 coupling as the optimiser
# uses it, where contacts may form and where the hand is probed for penetration.
name: shadow

base:
  # The fixed mount is replaced by a mocap body `hand_root` whose origin is the wrist joint centre
  # (robot0:wrist) and whose axes are the forearm's: +z from wrist to fingers, the palm faces -y.
  root_body: hand_root
  # Bodies whose contacts with the world (the table plane) are excluded: the forearm reaches
  # 0.3 m behind the wrist and would otherwise rest on the table in low side grasps.
  no_world_contact: ["robot0:forearm"]

coupling:
  # The MJCF's tendon T_*J1c keeps 0.00705*J0 - 0.00805*J1 within +-1 mm, and only J1 has an
  # actuator: J0 lies anywhere in ratio * J1 +- slack_rad (ratio = 0.00805/0.00705, slack =
  # 0.001/0.00705 rad, 8.1 deg). Flexing J1 from open fingers drags J0 along at the extension end
  # of that band, and a load on the distal pad holds it there: the grip stage's approach arrived
  # with every J0 10-11 deg short of ratio * J1 (J1 lagging its servo by ~2 deg), which put rim
  # claws' pads 2-6 mm off the bead. So the optimiser sets J0 = max(0, ratio * J1 - slack_rad),
  # the posture the hand really reaches; tests check both numbers against the model's tendon.
  ratio: 1.1418439716
  slack_rad: 0.1418439716
  pairs:            # [J0, J1] joint names
    - ["robot0:FFJ0", "robot0:FFJ1"]
    - ["robot0:MFJ0", "robot0:MFJ1"]
    - ["robot0:RFJ0", "robot0:RFJ1"]
    - ["robot0:LFJ0", "robot0:LFJ1"]

contacts:
  # Contact candidate points: on the pad side of finger capsules (capsule radius and length are
  # read from the model's geoms). Each finger's pad faces pad_axis in its link frames (-y for the
  # four fingers, which flex about +x; -x for the thumb, which flexes about +y: cf. the MJCF's touch
  # sites). Points lie on the capsule surface at `fractions` of the capsule's axial extent
  # (0 = proximal end of the cylinder, 1 = distal end) and `angles_deg` around the pad axis.
  # Fingertip (distal) pads only: grasps whose middle phalanges carried contacts rested them on
  # rims and pressed the object into the table instead of squeezing it (candidates stage).
  links:
    th: ["robot0:C_thdistal"]
    ff: ["robot0:C_ffdistal"]
    mf: ["robot0:C_mfdistal"]
    rf: ["robot0:C_rfdistal"]
    lf: ["robot0:C_lfdistal"]
  pad_axis:
    th: [-1.0, 0.0, 0.0]
    ff: [0.0, -1.0, 0.0]
    mf: [0.0, -1.0, 0.0]
    rf: [0.0, -1.0, 0.0]
    lf: [0.0, -1.0, 0.0]
  fractions: [0.0, 0.5, 1.0]
  angles_deg: [-45.0, 0.0, 45.0]

keypoints:
  # Penetration keypoints for self- and table-penetration: spheres along each capsule's axis
  # (radius = the capsule's) and on a grid inside each box (radius = the box's half thickness),
  # spaced at most spacing_m apart. Geoms listed in skip get none.
  spacing_m: 0.012
  skip: ["robot0:C_forearm"]
