# The paper's task (sections 5.2-5.4): grasp, place and hold the eggplant; cut it. Why: docs/cut_eggplant.md

version: 1
name: cut_eggplant
recordings: ../recordings/cut_eggplant   # the demonstrations (primitives and runs: cut_eggplant/)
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
      randomize: {x: [0.50, 0.65], y: [0.18, 0.33], yaw_deg: [-45, 5]}   # where Darias reaches every step
    board:
      body: cutting_board     # frame at the board's centre, 1 cm below its top surface
      randomize: {x: [0.60, 0.70], y: [-0.18, 0.00], yaw_deg: [-15, 15]}
    knife:
      body: knife             # frame at the handle's centre, blade along +x, edge toward -z
      # never randomized: it starts in the right hand
  # The cutting model: the knife's edge pressing and sliding on the eggplant's kerf cuts it.
  cutting:
    object: eggplant          # the part the left hand holds is kept
    end_piece: eggplant_end   # MuJoCo body cut off, welded to it until the cut is through
    weld: eggplant_cut
    kerf: eggplant_kerf       # geom of the uncut flesh the blade presses on
    sensor: blade_on_kerf     # contact sensor blade-kerf
    tool: knife
    edge: knife_edge          # site on the blade's edge
    section: eggplant_neck    # geom whose radius sets the full depth
    rate: 0.025               # depth per newton above the threshold per metre slid, 1/N
    force_threshold: 2.0      # N
    skin: 0.004               # m

# The knife starts in the right hand, held by friction (the simulator builds that start).
initial_posture:
  keyframe: home
  left: {hand: open}
  right:
    hand: knife_grip
    holding: knife
    grip:
      tcp: {position: [0.45, -0.22, 0.95], quat: [0.5, -0.5, 0.5, 0.5]}         # palm down, fingers to the left
      in_hand: {position: [-0.020, 0.0, -0.005], quat: [0.5, 0.5, -0.5, -0.5]}   # the handle under the palm, blade forward, edge down
      closing: {thumb: [0, 1.5, 1.0], index: [0, 1.8, 1.5], middle: [0, 1.8, 1.5], ring: [0, 1.8, 1.5], little: [0, 1.8, 1.5]}
      thumb_last: true        # the four fingers hook around the handle, then the thumb closes from below
      squeeze: [0.35, 0.19]   # rad beyond where the handle stopped j1, j2: below the servos' torque limits

# Absolute finger postures (rad): a finger sets j1 and j2 (j3 follows j2), or [j0, j1, j2].
hand_shapes:
  preshape:   {thumb: [0.26, 0.60, 0.20], index: [-0.26, 0.30, 0.27], middle: [0, 0.30, 0.27], ring: [0.13, 0.30, 0.27], little: [0.26, 0.30, 0.27]}
  wrap:       {thumb: [-0.26, 0.70, 0.40], index: [0.0, 1.3, 1.1], middle: [0, 0.5, 0.5], ring: [-0.13, 0.5, 0.5], little: [-0.26, 1.3, 1.1]}
  knife_grip: {thumb: [0.15, 0.95, 0.75], index: [0, 1.20, 0.95], middle: [0, 1.25, 1.0], ring: [0, 1.25, 1.0], little: [0, 1.20, 0.95]}
  let_go:     {thumb: [-0.26, 0, 0], index: [0, 0, 0], middle: [-0.26, 0, 0], ring: [0.26, 0, 0], little: [-0.26, 0, 0]}   # open, middle and ring spread

# Applied to every step that does not say otherwise.
defaults:
  speed: 2.0          # execute twice as fast as taught
  dmp:
    n_basis: 30       # kernels per DMP
    orientation: so3  # 'components': the paper's 4 quaternion DMPs, renormalized
    forcing_scaling: none   # the paper's forcing term (eq. 2): the demonstrated shape kept in metres
    forces: path      # what the teacher pressed with is learned: no goal offsets (docs/taught_forces.md)

# The scripted teacher (dmpctl record): jitter in timing, tremor and drift in metres.
teacher: {seed: 7, timing_jitter: 0.12, tremor: 0.0005, drift: 0.003}

arms:
  left:
    # (a) grasp the eggplant from above, palm down over its middle, fingers toward the cut end
    - name: grasp_eggplant
      goal:
        frame: eggplant       # wherever the eggplant lies (and however it is turned), grasp it there
        follow: true          # an eggplant bumped on the way: the hand goes where it is now (until the hand touches it)
      teach:                  # the waypoints' frame is the goal frame unless a waypoint says otherwise
        waypoints:
          - {position: [-0.06, 0.0, 0.08], rpy_deg: [0, 115, 0], hand: preshape, duration: 5.0, dwell: 1.0}    # above the grasp
          - {position: [-0.06, 0.0, 0.0], duration: 3.5, dwell: 0.5}                                           # palm on its back, pressing (about 15 N)
          - {position: [-0.06, 0.0, 0.0], hand: wrap, duration: 2.0, dwell: 1.0}                               # close the hand, still pressing

    # (b) lift it, carry it over the board, set it down across the board; then hold it there
    - name: place_on_board
      goal:
        frame: board
        follow: true            # a board bumped while the eggplant is carried over: the goal moves with it
      teach:
        waypoints:
          - {frame: eggplant, position: [-0.06, 0.0, 0.09], duration: 3.5, dwell: 0.5}     # lift straight up
          - {position: [0.0, 0.08, 0.13], rpy_deg: [0, 115, -90], duration: 4.5, dwell: 0.5}  # over the board
          - {position: [0.0, 0.08, 0.04], duration: 3.5, dwell: 1.0}                         # eggplant on the board, pressed down (about 17 N)

    # (e) after the cut, open the hand and move it up and away from the knife.
    - name: release
      wait_for: [cut]         # a step of the right arm: start only when its strokes are done
      goal:
        frame: board
      teach:
        waypoints:
          - {position: [0.0, 0.08, 0.04], hand: let_go, duration: 2.0, dwell: 0.5}    # open where the place aimed: the eggplant stays
          - {position: [0.0, 0.10, 0.15], duration: 5.0, dwell: 1.0}
          - {position: [-0.02, 0.25, 0.20], duration: 3.0, dwell: 0.5}

    # (f) the final posture, in the world frame (the home pose: palm down, fingers toward the other hand)
    - name: final
      goal:
        frame: world
      teach:
        waypoints:
          - {position: [0.55, 0.25, 0.95], quat: [0.5, 0.5, 0.5, -0.5], hand: open, duration: 9.0, dwell: 2.0}

  right:                      # orientations are the held knife's: blade level and vertical, edge down, forward
    # (c) bring the knife next to the cut, high and to the right of where the eggplant will lie
    - name: position_knife
      goal:
        frame: board
      teach:
        waypoints:
          - {position: [-0.14, -0.12, 0.22], quat: [0.3752, -0.5804, 0.4201, 0.5881], duration: 6.0, dwell: 1.0}
          - {position: [-0.14, -0.05, 0.19], duration: 4.0, dwell: 1.0}

    # (d) one sawing stroke in the eggplant's cut plane: down onto it, then push, pull, push, pull
    - name: cut
      wait_for: [place_on_board]      # the eggplant must lie on the board first
      repeat: {until: cut through, max: 8}   # stroke after stroke until the halves part
      tool: knife                     # the blade follows the taught stroke, wherever the knife sits in the hand
      goal:
        frame: eggplant
        path: frame           # the stroke turns with the eggplant (along the blade, across the eggplant)
      dmp:
        forcing_scaling: none   # each repeat starts near the goal: keep the stroke's shape
      teach:
        waypoints:
          - {frame: eggplant, position: [0.046, -0.217, 0.081], quat: [0.1662, 0.7215, 0.1142, -0.6624], duration: 2.5, dwell: 0.5}  # edge 2 cm above it
          - {frame: eggplant, position: [0.046, -0.097, 0.021], duration: 2.0}     # push, pressing down (up to 28 N)
          - {frame: eggplant, position: [0.046, -0.217, 0.008], duration: 2.5}     # pull, pressing
          - {frame: eggplant, position: [0.046, -0.097, -0.004], duration: 2.5}    # push, pressing
          - {frame: eggplant, position: [0.046, -0.157, -0.004], duration: 2.0, dwell: 1.0}  # pull, the edge on the board

    # (f) lift the knife out of the cut and go to the final posture.
    - name: final
      goal:
        frame: world
      teach:
        waypoints:
          - {frame: eggplant, position: [0.046, -0.157, 0.136], duration: 4.0, dwell: 0.5}
          - {position: [0.55, -0.25, 0.95], quat: [0.5, -0.5, 0.5, 0.5], duration: 6.0, dwell: 1.5}

# What success means (docs/task-files.md#checks); "no safety stop" is always checked.
checks:
  - name: grasped and lifted
    lifted: {object: eggplant, during: left.place_on_board, height: 0.03, slip: 0.03}
  - name: placed on the board
    placed: {object: eggplant, frame: board, after: left.place_on_board, position: 0.03, yaw_deg: 20, height: 0.01}
  - name: held still during the cut
    still: {object: eggplant, frame: board, during: right.cut, position: 0.01, angle_deg: 10, resting_as_after: left.place_on_board}
  - name: cut through
    cut_through: {pull: true}
  - name: knife still in hand
    in_hand: {object: knife, arm: right, position: 0.02, angle_deg: 15}
  - name: eggplant left on the board
    resting_on: {object: eggplant, support: board}
  - name: arms at the final posture
    at_goal: {steps: [left.final, right.final], position: 0.02, angle_deg: 10}
