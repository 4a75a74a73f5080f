# The paper's task (Learning Manipulation by Sequencing Motor Primitives with a Two-Armed Robot,
# sections 5.2-5.4): the left hand grasps the eggplant, places it on the tracked cutting board
# and holds it; the right hand, already holding the knife, positions it over the eggplant and
# cuts, three strokes; the left hand lets go; both arms go to a final posture.
#
# How a task file works
# - Each arm runs its own ordered list of steps. A step is taught once (dmpctl record), learned
#   as its own set of DMPs (dmpctl learn: 3 for the position, the orientation, 15 finger joints)
#   and executed (dmpctl run) from wherever the arm is, to the demonstrated end pose re-expressed
#   in the step's goal frame at the object's *current* pose, plus the goal offset.
# - `wait_for` makes a step start only after the named step of the *other* arm has finished
#   (all its repeats). While an arm waits it holds its last goal: the impedance controller keeps
#   pressing with the offsets, which is how the left hand holds the eggplant during the cut.
# - Units: metres, seconds, radians; keys ending in `_deg` are degrees. Orientations are of the
#   TCP frame (x out of the palm, z along the fingers, y toward the thumb of the right hand):
#   `rpy_deg: [roll, pitch, yaw]` about the frame's fixed x, y, z (R = Rz Ry Rx), or
#   `quat: [w, x, y, z]`. [0, 90, 0] is palm down with the fingers pointing forward (+x).
# - World frame: x forward over the table, y to the robot's left (the left arm is on +y), z up;
#   the table top is at z = 0.75 m; the workspace is x 0.30-0.80 m, y -0.35..0.35 m.
# - Waypoints relative to an object are placed from that object's pose when the demonstration
#   starts (the eggplant moves with the hand once grasped).
#
# Check a copy of this file with `dmpctl validate tasks/your_task.yaml`. For completion in an
# editor: `dmpctl schema > task.schema.json`, then put this first line in the task file
#   # yaml-language-server: $schema=task.schema.json

version: 1
name: cut_eggplant
description: Grasp an eggplant, place it on the cutting board and hold it; cut it with the knife.

scene:
  # model: ../robots/darias/scene.xml   # relative to this file; absent: the scene dmpctl ships
  table_height: 0.75
  workspace: {x: [0.30, 0.80], y: [-0.35, 0.35]}   # placements (given or random) stay inside
  objects:
    # name used in this file -> the MuJoCo body whose pose is tracked (its frame is the object's)
    # Randomize bounds: where Darias can serve every step (run's inverse-kinematics check, on a
    # grid, each object moved alone; the cut checked where the place step leaves the eggplant).
    # The eggplant turned left (yaw > 0) turns the left hand's fingers toward the robot: the
    # wrist runs out of range (+15 deg reachable only from x 0.55, +45 deg only from x 0.60-0.65);
    # turned right (to -45 deg) it is reachable everywhere from x 0.45. The board nearer than
    # x 0.58 leaves the place step's hand pose out of reach once it is turned (-15/+15 deg at
    # x 0.55 refused); from x 0.60 to 0.70 every yaw in +-15 deg is reachable.
    eggplant:
      body: eggplant          # frame on the long axis (local x), the cut plane is at x = +0.05
      description: the part the left hand holds; the end piece beyond the cut plane is 'eggplant_end'
      randomize: {x: [0.50, 0.65], y: [0.18, 0.33], yaw_deg: [-45, 5]}
    board:
      body: cutting_board     # frame at the board's centre, 1 cm below its top surface
      randomize: {x: [0.60, 0.70], y: [-0.18, 0.00], yaw_deg: [-15, 15]}
    knife:
      body: knife             # frame at the handle's centre, blade along +x, edge toward -z
      # never randomized: it starts in the right hand

# The robot starts in the scene's `home` keyframe (TCPs over the table, palms down), the left hand
# open and the knife in the right hand (for safety, as in the paper: section 5.2). With `holding:
# knife` the simulator's own knife-in-hand start is used (dmpctl/sim/knife.py), fingers included:
# the right hand's `hand` shape is then not applied.
initial_posture:
  keyframe: home
  left: {hand: open}
  right: {hand: knife_grip, holding: knife}

# Absolute finger postures (rad) that steps and the teacher refer to by name. A finger name sets
# its two flexion joints (j1 proximal, j2 medial; the distal j3 follows j2) to one value, or all
# three [j0 abduction, j1, j2]; a joint name like index_j1 sets one joint. 'open' is all zeros.
hand_shapes:
  # The left hand's grasp of the eggplant (trials in the simulator): fingers along the eggplant,
  # index and little spread to straddle it, then closed hard on its sides (1.3 rad commanded, far
  # beyond where the eggplant stops them: that is the squeeze), middle and ring resting lightly on
  # its back, the thumb from behind. The index is not turned inward: its base sits 6 mm closer to
  # the hand's middle than the little finger's (published layout), and turned inward it landed on
  # top of the eggplant, which then pivoted in the hand by 10-25 deg at lift-off (measured).
  preshape:   {thumb: [0.26, 0.60, 0.20], index: [-0.26, 0.30, 0.27], middle: [0, 0.30, 0.27], ring: [0.13, 0.30, 0.27], little: [0.26, 0.30, 0.27]}
  wrap:       {thumb: [-0.26, 0.70, 0.40], index: [0.0, 1.3, 1.1], middle: [0, 0.5, 0.5], ring: [-0.13, 0.5, 0.5], little: [-0.26, 1.3, 1.1]}
  knife_grip: {thumb: [0.15, 0.95, 0.75], index: [0, 1.20, 0.95], middle: [0, 1.25, 1.0], ring: [0, 1.25, 1.0], little: [0, 1.20, 0.95]}

# Applied to every step that does not say otherwise.
defaults:
  speed: 2.0          # execute twice as fast as taught (about 8 s a step, as in section 5.4)
  dmp:
    n_basis: 30       # more kernels follow the demonstration closer, fewer smooth it more
    orientation: so3  # 'components': the paper's 4 quaternion DMPs, renormalized
    # The paper's forcing term (eq. 2) has no (g - y0) factor: the demonstrated shape is kept in
    # metres. Scaling it by (g - y0) / (g_demo - y0_demo) breaks steps whose start and goal are
    # close in some dimension: place_on_board's start and goal heights differ by 23 mm taught but
    # 9 mm executed, which shrank its lift to 40 % (the eggplant was never lifted).
    forcing_scaling: none

# The scripted teacher (dmpctl record --teacher scripted) drags the arm through forces along the
# waypoints, with human-like jitter in timing, a slow drift and a small tremor.
teacher: {seed: 7, timing_jitter: 0.12, tremor: 0.0005, drift: 0.003}

arms:
  left:
    # (a) reach the eggplant and grasp it from above: palm down over its middle (the TCP 6 cm
    # behind its frame, about 4 cm behind its centre of mass: held at its back end, 8.5 cm behind,
    # it hung from the fingers and turned), the fingers along it toward the cut end, pitched 25 deg
    # down (rpy [0, 115, 0]) so the thumb clears the table.
    - name: grasp_eggplant
      goal:
        frame: eggplant       # wherever the eggplant lies (and however it is turned), grasp it there
        offset:
          # Squeeze (section 5.4): the finger primitives are learned from the *commanded* finger
          # joints (hand_target), and the command 'wrap' is already far beyond where the eggplant
          # stops the fingers: the low-gain finger controllers press hard without a finger offset.
          # Press (the position offset): the executed hand stops short of the taught end (the
          # teacher pressed through forces); 1 cm lower puts the palm on the eggplant's back at
          # every placement. Measured on 10 placements (grasp and place only): 0 cm: 5 held,
          # the others dropped it where the arm reaches far; 2 cm: 4 held, it was squeezed out
          # at the near ones; 1 cm: all held (lift 56-66 mm, 12-29 mm slip, placed within 6 mm, 3 deg).
          position: [0.0, 0.0, -0.01]
          fingers: {thumb: 0.0, index: 0.0, middle: 0.0, ring: 0.0, little: 0.0}
      teach:                  # the waypoints' frame is the goal frame unless a waypoint says otherwise
        waypoints:
          - {position: [-0.06, 0.0, 0.08], rpy_deg: [0, 115, 0], hand: preshape, duration: 5.0, dwell: 1.0}    # above the grasp
          - {position: [-0.06, 0.0, -0.032], duration: 3.5, dwell: 0.5}                                        # palm on its back
          - {position: [-0.06, 0.0, -0.032], hand: wrap, duration: 2.0, dwell: 1.0}                            # close the hand

    # (b) lift it, carry it over the board and set it down; then hold it there. The hand keeps
    # its orientation (rpy [0, 115, -90] in the board's frame is the grasp's at the eggplant's
    # start pose), so the eggplant lies across the board along the world y, its cut end toward
    # the knife.
    - name: place_on_board
      goal:
        frame: board
        offset:
          position: [0.0, 0.0, -0.01]   # aim 1 cm into the board: the hand presses the eggplant down
          # keep the grasp's squeeze (the commands carry it over): +0.2 more squeezed the small
          # eggplant out of the hand while carrying it (measured)
          fingers: {thumb: 0.0, index: 0.0, middle: 0.0, ring: 0.0, little: 0.0}
      teach:
        waypoints:
          - {frame: eggplant, position: [-0.06, 0.0, 0.09], duration: 3.5, dwell: 0.5}     # lift straight up
          - {position: [0.0, 0.08, 0.13], rpy_deg: [0, 115, -90], duration: 4.5, dwell: 0.5}  # over the board
          - {position: [0.0, 0.08, 0.005], duration: 3.5, dwell: 1.0}                        # eggplant on the board

    # (e) after the cut, open the hand and move it up and away from the knife.
    - name: release
      wait_for: [cut]         # a step of the right arm: start only when its three strokes are done
      goal:
        frame: board
      teach:
        waypoints:
          - {position: [0.0, 0.08, 0.005], hand: open, duration: 2.0, dwell: 0.5}
          - {position: [0.0, 0.10, 0.15], duration: 5.0, dwell: 1.0}
          - {position: [-0.02, 0.25, 0.20], duration: 3.0, dwell: 0.5}

    # (f) the final posture, in the world frame: it does not depend on where the objects are
    # (the home pose: palm down, fingers toward the other hand).
    - name: final
      goal:
        frame: world
      teach:
        waypoints:
          - {position: [0.55, 0.25, 0.95], quat: [0.5, 0.5, 0.5, -0.5], hand: open, duration: 9.0, dwell: 2.0}

  right:
    # The knife as the simulator's task start holds it (dmpctl/sim/knife.py). A person aligns the
    # blade, not the hand: the orientations below keep the blade level and vertical, its edge
    # down, pointing forward (away from the robot) along the cut plane (the knife sits in the
    # grip turned from the hand's axes: the quaternions are that hold's, measured in the
    # simulator); the middle of the edge is about 5 cm below the handle, below the fingers.
    #
    # (c) bring the knife next to the cut. It runs while the left arm brings the eggplant, so it
    # waits high and to the right of where the eggplant will lie.
    - name: position_knife
      goal:
        frame: board
      teach:
        waypoints:
          - {position: [-0.14, -0.12, 0.22], quat: [0.3752, -0.5804, 0.4201, 0.5881], duration: 6.0, dwell: 1.0}
          - {position: [-0.14, -0.05, 0.19], duration: 4.0, dwell: 1.0}

    # (d) one sawing stroke, taught where the eggplant now lies (a person looks: the waypoints
    # are in the eggplant's frame, the blade in its cut plane x = 0.05, across it), down onto it,
    # then push, pull, push, pull along the blade (12 cm) while pressing down (the hand aims
    # about a centimetre below where the blade can go), until the edge presses on the board.
    # The goal is relative to the eggplant, and so is the whole stroke (path: frame): the knife
    # meets the cut wherever and however turned the eggplant ended up on the board. (Relative to
    # the board, a placement that turned the eggplant by 13-25 deg in the hand sent the blade
    # beside the kerf; with only the goal following the eggplant, the stroke kept its taught world
    # direction and sawed across the cut plane.) A taught stroke alone does not cut through
    # (section 5.4): it is repeated three times, and the goal offset makes the blade aim 3 cm
    # lower than taught, so that it presses.
    - name: cut
      wait_for: [place_on_board]      # the eggplant must lie on the board first
      repeat: 3
      goal:
        frame: eggplant
        path: frame           # the stroke turns with the eggplant (along the blade, across the eggplant)
        offset: {position: [0.0, 0.0, -0.03]}   # -0.02 cut 31 mm of 40 in three strokes (measured)
      dmp:
        # Each repetition starts where the previous one ended, close to the goal: scaling the
        # forcing term by (goal - start) would flatten the stroke to nothing.
        forcing_scaling: none
      teach:
        waypoints:
          - {frame: eggplant, position: [0.046, -0.217, 0.081], quat: [0.1662, 0.7215, 0.1142, -0.6624], duration: 2.5, dwell: 0.5}  # edge 2 cm above it
          - {frame: eggplant, position: [0.046, -0.097, 0.041], duration: 2.0}     # push, pressing down
          - {frame: eggplant, position: [0.046, -0.217, 0.028], duration: 2.5}     # pull
          - {frame: eggplant, position: [0.046, -0.097, 0.016], duration: 2.5}     # push
          - {frame: eggplant, position: [0.046, -0.157, 0.008], duration: 2.0, dwell: 1.0}  # pull, the edge pressing on the board

    # (f) lift the knife out of the cut and go to the final posture.
    - name: final
      goal:
        frame: world
      teach:
        waypoints:
          - {frame: eggplant, position: [0.046, -0.157, 0.136], duration: 4.0, dwell: 0.5}
          - {position: [0.55, -0.25, 0.95], quat: [0.5, -0.5, 0.5, 0.5], duration: 6.0, dwell: 1.5}
