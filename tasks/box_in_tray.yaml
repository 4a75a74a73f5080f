# One-arm pick and place: the right hand pinches a 5 cm cube off the table and puts it into an open
# tray (a floor and four walls); both lie anywhere in their randomize bounds. Why: docs/box_in_tray.md

version: 1
name: box_in_tray
recordings: ../recordings/box_in_tray   # the demonstrations (primitives and runs: box_in_tray/)
description: Pick a cube off the table with the right hand and place it into an open tray.

scene:
  model: scenes/box_in_tray.xml   # the Darias, the table, the cube and the tray
  table_height: 0.75
  workspace: {x: [0.30, 0.80], y: [-0.35, 0.35]}
  objects:
    box:
      body: box               # 50 mm cube, 0.2 kg, frame at its centre
      randomize: {x: [0.40, 0.64], y: [-0.16, 0.10], yaw_deg: [-45, 45]}
    tray:
      body: tray              # 160 x 200 mm inside, walls 52 mm above the floor; frame at the centre of its bottom
      randomize: {x: [0.44, 0.78], y: [-0.35, -0.10], yaw_deg: [-30, 30]}

initial_posture:
  keyframe: home
  left:                       # out of the right hand's way: TCP at (0.55, 0.33, 0.95), palm down (home: 0.60, 0.20, 0.90)
    hand: open
    joints: {a1: -0.150, a2: 1.342, a3: 1.854, a4: -1.754, a5: -0.384, a6: 1.096, a7: -1.293}
  right: {hand: open}

# Absolute finger postures (rad): a finger sets j1 and j2 (j3 follows j2), or [j0, j1, j2].
# A pinch: the thumb's tip on the box's far face, index and middle on its near face; ring and
# little curled up out of the way (above the tray's walls).
hand_shapes:
  pinch_open: {thumb: [-0.2, 0.35, 0.0], index: [0, 0.12, 0.0], middle: [0, 0.12, 0.0], ring: [0, 1.2, 1.1], little: [0, 1.2, 1.1]}
  pinch:      {thumb: [-0.2, 1.0, 0.3], index: 0.2, middle: 0.2, ring: [0, 1.2, 1.1], little: [0, 1.2, 1.1]}

defaults:
  speed: 2.0
  dmp:
    n_basis: 30
    orientation: so3
    forcing_scaling: none

teacher: {seed: 7, timing_jitter: 0.12, tremor: 0.0005, drift: 0.003}

arms:
  right:
    # (a) fingers down, the palm facing the box's +x face and tilted 15 deg down (rpy [180, 15, 0]
    # in the box frame); over the box, down until the fingertips are beside it just above the table; pinch
    - name: grasp
      goal:
        frame: box
        offset:
          fingers: {thumb: 0.0, index: 0.0, middle: 0.0, ring: 0.0, little: 0.0}   # 'pinch' already squeezes
      teach:
        waypoints:
          - {position: [0.023, 0.03, 0.20], rpy_deg: [180, 15, 0], hand: pinch_open, duration: 5.0, dwell: 1.0}   # above the box
          - {position: [0.023, 0.03, 0.087], duration: 3.5, dwell: 0.5}                                           # fingertips beside it, just above the table
          - {position: [0.023, 0.03, 0.087], hand: pinch, duration: 1.5, dwell: 1.0}                              # pinch

    # (b) straight up: the box's bottom 13 cm above the table, the fingertips well above the tray's walls
    - name: lift
      goal:
        frame: box
      teach:
        waypoints:
          - {position: [0.023, 0.03, 0.24], duration: 8.0, dwell: 2.0}

    # (c) over the tray, then down into it until the box is 5 mm above its floor (box at (5, -20) mm in the tray frame)
    - name: carry
      goal:
        frame: tray
      teach:
        waypoints:
          - {position: [0.028, 0.01, 0.24], rpy_deg: [180, 15, 0], duration: 6.0, dwell: 0.5}
          - {position: [0.028, 0.01, 0.128], duration: 4.5, dwell: 1.0}

    # (d) open the thumb (the box drops onto the floor), then open the hand on the way up and out
    - name: release
      goal:
        frame: tray
      teach:
        waypoints:
          - {position: [0.028, 0.01, 0.128], hand: pinch_open, duration: 2.0, dwell: 1.0}
          - {position: [0.028, 0.01, 0.22], hand: open, duration: 6.0, dwell: 1.0}

    # (e) the home pose
    - name: final
      goal:
        frame: world
      teach:
        waypoints:
          - {position: [0.60, -0.20, 0.90], quat: [0.5, -0.5, 0.5, 0.5], hand: open, duration: 9.0, dwell: 2.0}

# What success means (docs/task-files.md); "no safety stop" is always checked.
checks:
  - name: lifted off the table
    lifted: {object: box, during: right.lift, height: 0.05, slip: 0.02}      # taught: rises 149 mm, slips 2 mm
  - name: placed in the tray
    placed: {object: box, frame: tray, after: right.release, position: 0.03, yaw_deg: 20, height: 0.01}   # on the floor where taught
  - name: inside the tray
    inside: {object: box, container: tray, margin: 0.02}   # its centre 2 cm inside the tray's outer box: on a wall it is not
  - name: resting on the tray
    resting_on: {object: box, support: tray}                # the tray carries it (its weight: 1.96 N)
  - name: let go
    contact: {between: [box, right_hand], touching: false}  # the hand let go
  - name: arm at the final posture
    at_goal: {steps: [right.final], position: 0.02, angle_deg: 10}
