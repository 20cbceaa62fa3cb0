# Franka Panda putting a book into a cabinet's top layer (paper Sec. V-C, Fig. 3-4, Table III;
# numbers from the reference's "Franka Panda putting a book into a cabinet").
# Used by nullspace_rl.envs.make_env("panda_book").
#
# The environment's action is the joint velocity command (rad/s, bounded by the controller limit
# set's 2 rad/s). Two constraint phases (safety.phases C0, C1) and the switch between them are
# consumed by the transforms. All scene geometry (cabinet, cuboids, lines, book) is visual only: the
# constraints, not contacts, keep the robot and the book away from the cabinet, so a baseline's
# violations are measured rather than blocked by contacts.
name: panda_book

robot:
  asset: panda
  end_effector: ee        # site 0.1 m beyond the flange along its z axis
  limits: controller
  # The reference's world placement: base at (0, 0.425, 0) "turned by pi/2". Read as +90 deg about
  # z it is inconsistent with the cuboids: the robot then faces away from the cabinet (base x axis =
  # world +y), the reference's Panda reset/posture pose puts the end effector at (0, 0.673, 0.38),
  # 0.47 m outside the C0 cuboid (y <= 0.2), and the target is reached only by folding the arm back
  # over its base (IK solutions with q2 < 0 and |q3| near 2.8). We turn it by -90 deg (base x axis =
  # world -y, towards the cabinet): that pose's end effector is then at (0, 0.177, 0.38), inside
  # C0, and the target is reached facing the cabinet (IK: all four corners on their lines at
  # q = (0.065, 0.346, 0.121, -1.186, 1.764, 3.323, 2.119), within the controller limits).
  base: {pos: [0.0, 0.425, 0.0], yaw_deg: -90.0}

control_timestep: 0.01    # s; controller period (100 Hz), a whole multiple of the physics 0.002 s
# Reset pose (our choice; the reference's Panda pose does not hold the book upright): the book
# upright and world-aligned, centre at (0, 0.04, 0.55): end effector at (0, 0.02, 0.55), inside the
# C0 cuboid (0.12 m from y = -0.1, 0.18 m from y = 0.2, 0.35 m from z = 0.9); corners at
# y in {-0.03, 0.11}, z in {0.45, 0.65} (the lower two below the switch height 0.555, so an
# episode starts in C0 and must lift the book). Found with nullspace_rl.envs.solve_site_ik on the
# four corners, rounded to 1e-4 rad; nearest controller joint limit: 0.325 rad (joint4 lower).
start_q: [-0.5133, -1.0474, 0.5367, -2.6745, 2.4022, 2.8413, 1.971]

book:
  attach_to: hand         # welded to the hand body (no joint), gravity compensated like the links
  size: [0.032, 0.14, 0.20]   # m, full extents along the book's x (thickness), y, z
  mass: 0.453             # kg
  pos: [0.0, 0.0, 0.08]   # m, book centre in the hand frame: 0.08 m out along the fingers
  # Book axes in the hand frame: x (thickness) along the fingers' closing direction (hand y),
  # y backwards along the fingers (-hand z), z = -hand x. Held with the fingers pointing at the
  # cabinet (hand z = world -y), the book frame is world-aligned: the corners' (y, z) offsets below
  # are their world (y, z) offsets. The C1 axis-alignment task uses the same book x axis.
  xyaxes: [0.0, 1.0, 0.0, 0.0, 0.0, -1.0]
  rgba: [0.8, 0.7, 0.2, 1.0]
  # Corners of interest, book frame (sites book_corner_0..3); corner i goes to target_lines[i].
  corners:
    - [0.0, -0.07, 0.1]
    - [0.0, 0.07, 0.1]
    - [0.0, 0.07, -0.1]
    - [0.0, -0.07, -0.1]

# (y, z) of each corner's target line (a line along world x): the book upright in the top layer.
target_lines: [[-0.39, 0.78], [-0.25, 0.78], [-0.25, 0.58], [-0.39, 0.58]]

reward:                   # eq. (11) without the constraint term (added by the monitor transform)
  distance_weight: 10.0   # alpha_0: r = -alpha_0 * sum_i delta_i
  success_distance: 0.1   # m; bonus and termination when sum_i delta_i < this
  success_bonus: 500.0

scene:
  light: {pos: [0.0, 0.0, 3.0], dir: [0.0, 0.0, -1.0]}
  camera: {pos: [1.5, 0.9, 1.3], target: [0.0, -0.1, 0.55]}
  floor: {half_size: [2.0, 2.0], rgba: [0.85, 0.85, 0.85, 1.0]}
  # Cabinet frame at (0, -0.4, 0) turned by 180 deg (reference). The reference gives "back and side
  # panels at +-0.32 m"; we read it as a cabinet 0.64 m wide and 0.64 m deep centred on its frame:
  # side panels' inner faces at x = +-0.32, back panel's inner face at local y = +0.32 (world
  # y = -0.72), open front at local y = -0.32 (world y = -0.08, facing the robot). Consistent with
  # the cuboids: C1 (x in [-0.2, 0.2], y >= -0.45, z in [0.56, 0.8]) lies inside the top layer
  # (floor 0.555, top board 0.83-0.85), the target lines (y in [-0.39, -0.25]) lie inside it, and
  # C0 (y >= -0.1) lets the end effector reach at most 0.02 m past the open front (y = -0.08).
  cabinet:
    pos: [0.0, -0.4, 0.0]
    yaw_deg: 180.0
    half_width: 0.32
    half_depth: 0.32
    shelf_heights: [0.85, 0.555, 0.375, 0.175]   # top surface of each board, cabinet frame
    board_half_thickness: 0.01
    rgba: [0.6, 0.45, 0.3, 0.45]
  target_line: {half_length: 0.3, radius: 0.004, rgba: [0.9, 0.1, 0.1, 1.0]}
  constraints:
    center: [0.0, 0.0, 0.0]
    plane_half_size: [0.5, 0.5]
    plane_half_thickness: 0.002
    cylinder_half_height: 0.05
    phase_rgba: {C0: [0.2, 0.4, 1.0, 0.15], C1: [0.2, 0.9, 0.2, 0.2]}

# Two constraint phases, the form nullspace_rl.transforms.make_safe_env takes (stacks =
# safety.phases, switches = safety.switches). C0 (the first phase: every episode starts in it): end
# effector inside the C0 cuboid, and (our addition, not the reference's) the book corners inside C1's
# walls: C1's cuboid with its floor moved down to the ground. C1 (after the switch): every book corner
# inside the C1 cuboid, and the book's x axis along world x (the book x axis is hand y, see
# book.xyaxes). Joint limits on top, the RL task (3-D end-effector acceleration) and the posture (the
# reset pose; our choice, the reference names none for this task) below. Why C1's walls are in C0:
# docs/training.md, "The book: what exploration has to find" (with the reference's C0 alone the
# switch is either unsafe or almost never safe to make, and nothing is learned).
safety:
  phases:
    C0:
      levels:
        - - {type: joint_limits, name: joint_limits, kp: 1.0, kd: 2.0}
        - - {type: box, name: c0_cuboid, points: ee, lower: [-0.2, -0.1, 0.0], upper: [0.2, 0.2, 0.9], kp: 1.0, kd: 2.0}
          # C1's cuboid [-0.2, 0.2] x [-0.45, 0.2] x [0.56, 0.8] with its floor moved down to the ground.
          - type: box
            name: c1_walls
            points: [book_corner_0, book_corner_1, book_corner_2, book_corner_3]
            lower: [-0.2, -0.45, 0.0]
            upper: [0.2, 0.2, 0.8]
            kp: 1.0
            kd: 2.0
        - - {type: acceleration_command, name: rl_command, point: ee, axes: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]}
        # nominal_q: relative interpolation of this file's start_q (works when nested under `env`).
        - - {type: posture, name: posture, nominal_q: "${.......start_q}", kp: 1.0, kd: 2.0}
    C1:
      levels:
        - - {type: joint_limits, name: joint_limits, kp: 1.0, kd: 2.0}
        - - type: box
            name: c1_cuboid
            points: [book_corner_0, book_corner_1, book_corner_2, book_corner_3]
            lower: [-0.2, -0.45, 0.56]
            upper: [0.2, 0.2, 0.8]
            kp: 1.0
            kd: 2.0
        - - {type: axis_alignment, name: book_x_along_world_x, link: hand, local_axis: [0.0, 1.0, 0.0], target_axis: [1.0, 0.0, 0.0], kp: 1.0, kd: 2.0}
        - - {type: acceleration_command, name: rl_command, point: ee, axes: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]}
        - - {type: posture, name: posture, nominal_q: "${.......start_q}", kp: 1.0, kd: 2.0}
  # Enter C1 once all four corners are above the top layer's floor (the reference's condition) and
  # C1's constraints hold and will keep holding under their own dynamics (target_phase_safe: every
  # C1 row has e <= tolerance and de/dt + lambda (e - tolerance) <= 0). The reference's condition
  # alone lets the switch happen in a state that already breaks C1 (with the reference's C0, corners
  # up to y = 0.29 against C1's 0.2, or beside C1's side walls) or that moves towards a C1 wall too
  # fast to stop: both then count as violations. The tolerance: a wall of C1 that C0 already enforces
  # and that the command presses against settles about 1e-6 m outside it, which would otherwise block
  # the switch for good. Each switch fires at most once per episode.
  switches:
    - from: C0
      to: C1
      condition:
        type: all
        of:
          - {type: points_above, points: [book_corner_0, book_corner_1, book_corner_2, book_corner_3], height: 0.555}
          - {type: target_phase_safe, tolerance: 1.0e-5}
