# A frozen copy of an early tasks/cut_eggplant.yaml: the validation tests mutate its exact text,
# so it must not change when the shipped task is re-tuned. It must stay a valid task file.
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
    eggplant:
      body: eggplant          # frame on the long axis (local x), the cut plane is at x = +0.05
      description: the part the left hand holds; the end piece beyond the cut plane is 'eggplant_end'
      randomize: {x: [0.40, 0.60], y: [0.20, 0.33], yaw_deg: [-45, 45]}
    board:
      body: cutting_board     # frame at the board's centre, 1 cm below its top surface
      randomize: {x: [0.45, 0.65], y: [-0.15, 0.00], yaw_deg: [-15, 15]}
    knife:
      body: knife             # frame at the handle's centre, blade along +x, edge toward -z
      # never randomized: it starts in the right hand

# The robot starts in the scene's `home` keyframe (TCPs over the table, palms down), the left hand
# open and the knife in the right hand (for safety, as in the paper: section 5.2).
initial_posture:
  keyframe: home
  left: {hand: open}
  right: {hand: knife_grip, holding: knife}

# Absolute finger postures (rad) that steps and the teacher refer to by name. A finger name sets
# its two flexion joints (j1 proximal, j2 medial; the distal j3 follows j2) to one value, or all
# three [j0 abduction, j1, j2]; a joint name like index_j1 sets one joint. 'open' is all zeros.
hand_shapes:
  preshape:   {thumb: [0.25, 0.30, 0.20], index: 0.30, middle: 0.30, ring: 0.30, little: 0.30}
  wrap:       {thumb: [0.25, 0.80, 0.55], index: 0.90, middle: 0.90, ring: 0.90, little: 0.85}  # around a 3 cm radius
  knife_grip: {thumb: [0.15, 0.95, 0.75], index: [0, 1.20, 0.95], middle: [0, 1.25, 1.0], ring: [0, 1.25, 1.0], little: [0, 1.20, 0.95]}

# Applied to every step that does not say otherwise.
defaults:
  speed: 2.0          # execute twice as fast as taught (about 8 s a step, as in section 5.4)
  dmp:
    n_basis: 30       # more kernels follow the demonstration closer, fewer smooth it more
    orientation: so3  # 'components': the paper's 4 quaternion DMPs, renormalized
    forcing_scaling: goal_distance

# The scripted teacher (dmpctl record --teacher scripted) drags the arm through forces along the
# waypoints, with human-like jitter in timing, a slow drift and a small tremor.
teacher: {seed: 7, timing_jitter: 0.12, tremor: 0.0005, drift: 0.003}

arms:
  left:
    # (a) reach the eggplant and grasp it from above, fingers across its long axis.
    - name: grasp_eggplant
      goal:
        frame: eggplant       # wherever the eggplant lies (and however it is turned), grasp it there
        offset:
          # Squeeze (section 5.4): the fingers aim 0.2 rad further closed than taught, so that
          # the low-gain finger controllers press on the eggplant instead of just touching it.
          fingers: {thumb: 0.2, index: 0.2, middle: 0.2, ring: 0.2, little: 0.2}
      teach:                  # the waypoints' frame is the goal frame unless a waypoint says otherwise
        waypoints:
          - {position: [-0.04, 0.0, 0.14], rpy_deg: [0, 90, -90], hand: preshape, duration: 5.0, dwell: 1.0}   # above the grasp
          - {position: [-0.04, 0.0, 0.005], duration: 3.5, dwell: 0.5}                                         # palm on top
          - {position: [-0.04, 0.0, 0.005], hand: wrap, duration: 2.0, dwell: 1.0}                             # close the hand

    # (b) lift it, carry it over the board and set it down; then hold it there.
    - name: place_on_board
      goal:
        frame: board
        offset:
          position: [0.0, 0.0, -0.01]   # aim 1 cm into the board: the hand presses the eggplant down
          fingers: {thumb: 0.2, index: 0.2, middle: 0.2, ring: 0.2, little: 0.2}   # keep squeezing
      teach:
        waypoints:
          - {frame: eggplant, position: [-0.04, 0.0, 0.15], duration: 3.5, dwell: 0.5}    # lift straight up
          - {position: [-0.06, 0.0, 0.16], rpy_deg: [0, 90, -90], duration: 4.5, dwell: 0.5}  # over the board
          - {position: [-0.06, 0.0, 0.042], duration: 3.5, dwell: 1.0}                     # eggplant on the board

    # (e) after the cut, open the hand and move it up and away from the knife.
    - name: release
      wait_for: [cut]         # a step of the right arm: start only when its three strokes are done
      goal:
        frame: board
      teach:
        waypoints:
          - {position: [-0.06, 0.0, 0.042], hand: open, duration: 2.0, dwell: 0.5}
          - {position: [-0.06, 0.02, 0.18], duration: 5.0, dwell: 1.0}
          - {position: [-0.08, 0.15, 0.22], duration: 3.0, dwell: 0.5}

    # (f) the final posture, in the world frame: it does not depend on where the objects are.
    - name: final
      goal:
        frame: world
      teach:
        waypoints:
          - {position: [0.45, 0.28, 1.00], rpy_deg: [0, 90, 0], hand: open, duration: 9.0, dwell: 2.0}

  right:
    # (c) bring the knife next to the cut, blade across where the eggplant will lie. It runs while
    # the left arm brings the eggplant, so it waits high and to the right (the blade's lower edge
    # 4 cm above the carried eggplant, its tip short of the eggplant's side).
    # Knife grip assumed (the knife_grip shape with the knife body's frame at the TCP): handle
    # across the palm along the TCP's y, so with rpy [0, 180, 0] (palm toward the robot, fingers
    # down) the blade points to +y and its edge down, 2.6 cm below the TCP.
    - name: position_knife
      goal:
        frame: board
      teach:
        waypoints:
          - {position: [0.03, -0.25, 0.30], rpy_deg: [0, 180, 0], duration: 6.0, dwell: 1.0}
          - {position: [0.03, -0.25, 0.26], duration: 4.0, dwell: 1.0}

    # (d) one sawing stroke: over the cut plane (board x = 0.03: the eggplant lies at x = -0.02,
    # its cut plane 5 cm further) and down onto the eggplant, then push, pull, push, pull while
    # descending.
    # A taught stroke alone does not cut through (section 5.4): it is repeated three times, and
    # the goal offset makes the blade aim 2 cm lower than taught, so that it presses.
    - name: cut
      wait_for: [place_on_board]      # the eggplant must lie on the board first
      repeat: 3
      goal:
        frame: board
        offset: {position: [0.0, 0.0, -0.02]}
      dmp:
        # Each repetition starts where the previous one ended, close to the goal: scaling the
        # forcing term by (goal - start) would flatten the stroke to nothing.
        forcing_scaling: none
      teach:
        waypoints:
          - {position: [0.03, -0.155, 0.10], duration: 2.5, dwell: 0.5}   # edge on the eggplant
          - {position: [0.03, -0.095, 0.085], duration: 2.0}              # push
          - {position: [0.03, -0.195, 0.07], duration: 2.5}               # pull
          - {position: [0.03, -0.115, 0.055], duration: 2.5}              # push
          - {position: [0.03, -0.155, 0.045], duration: 2.0, dwell: 1.0}  # pull, about 1 cm above the board

    # (f) lift the knife out of the cut and go to the final posture.
    - name: final
      goal:
        frame: world
      teach:
        waypoints:
          - {frame: board, position: [0.03, -0.155, 0.25], duration: 4.0, dwell: 0.5}
          - {position: [0.45, -0.28, 1.00], rpy_deg: [0, 180, 0], duration: 6.0, dwell: 1.5}
