# A bimanual task: the left hand holds a tray and presents it, the right hand serves a cube onto
# it, the left hand sets the tray down with the cube on it. Why each value: docs/serve_cube.md

version: 1
name: serve_cube
recordings: ../recordings/serve_cube   # the demonstrations (primitives and runs: serve_cube/)
description: The left hand presents a tray; the right hand picks a cube from the table and places it on the tray; the left hand sets the tray down.

scene:
  model: scenes/serve_cube.xml   # the Darias, a table, the tray and the cube (relative to this file)
  table_height: 0.75
  workspace: {x: [0.30, 0.80], y: [-0.35, 0.35]}
  objects:
    tray:
      body: tray              # frame at the plate's centre, 4 mm below its top; the handle behind it (-x), 58 mm higher
      description: held by the left hand from the start (never randomized)
    cube:
      body: cube              # frame at its centre
      randomize: {x: [0.49, 0.70], y: [-0.35, -0.03], yaw_deg: [0, 30]}

# The tray starts in the left hand, held by its handle by friction: the default grip (the mirror
# image of the shipped knife grip: palm down, fingers to the right), the plate forward.
initial_posture:
  keyframe: home
  left:
    holding: tray
    grip:
      # the tray's frame in the TCP frame: the handle's centre where the default grip puts a
      # handle's frame ([-0.020, 0, -0.005]) plus the plate 155 mm forward and 58 mm lower
      in_hand: {position: [0.038, 0.155, -0.005], quat: [0.5, -0.5, -0.5, 0.5]}
  right: {hand: open}

# Absolute finger postures (rad): a finger sets j1 and j2 (j3 follows j2), or [j0, j1, j2].
hand_shapes:
  pinch_open: {thumb: [0, 0.1, 0.0], index: 0.0, middle: 0.0, ring: 0.0, little: 0.0}
  pinch:      {thumb: [0, 1.3, 0.6], index: 0.9, middle: 0.9, ring: 0.9, little: 0.9}
  let_go:     {thumb: [0, 0.5, 0.0], index: 0.0, middle: 0.0, ring: 0.0, little: 0.0}

defaults:
  speed: 2.0
  dmp:
    n_basis: 30
    orientation: so3
    forcing_scaling: none

teacher: {seed: 7, timing_jitter: 0.12, tremor: 0.0005, drift: 0.003}

arms:
  left:
    # (a) bring the tray to the middle of the table, the plate level, in front of the hand
    - name: present_tray
      goal:
        frame: world
      teach:
        waypoints:
          - {position: [0.44, 0.16, 0.95], quat: [0.5, 0.5, 0.5, -0.5], duration: 5.0, dwell: 1.5}
          - {position: [0.42, 0.10, 0.93], duration: 5.0, dwell: 2.0}

    # (e) once the right hand has let go of the cube: lower the tray until the plate lies on the table
    - name: set_down
      wait_for: [release_cube]
      goal:
        frame: world
      teach:
        waypoints:
          - {position: [0.44, 0.13, 0.86], duration: 5.0, dwell: 0.5}
          - {position: [0.45, 0.14, 0.795], duration: 4.0, dwell: 1.5}

    # (f) open the hand, pull it back along the handle (toward the wrist) until the thumb is out
    #     from under it, lift it
    - name: release_tray
      goal:
        frame: tray
      teach:
        waypoints:
          - {frame: world, position: [0.45, 0.14, 0.80], hand: let_go, duration: 2.5, dwell: 1.0}
          - {frame: world, position: [0.45, 0.28, 0.802], duration: 3.5, dwell: 0.5}
          - {frame: world, position: [0.46, 0.28, 0.92], duration: 3.5, dwell: 1.0}

    # (g) the final posture (the home pose)
    - name: final
      goal:
        frame: world
      teach:
        waypoints:
          - {position: [0.55, 0.25, 0.95], quat: [0.5, 0.5, 0.5, -0.5], hand: open, duration: 9.0, dwell: 2.0}

  right:
    # (b) reach the cube from behind, palm forward, thumb down, and pinch it
    - name: grasp_cube
      goal:
        frame: cube
      teach:
        waypoints:
          - {position: [0.01, -0.045, 0.14], rpy_deg: [-90, 0, 0], hand: pinch_open, duration: 5.0, dwell: 0.5}
          - {position: [0.01, -0.045, 0.04], duration: 3.5, dwell: 0.5}
          - {position: [0.01, -0.045, 0.04], hand: pinch, duration: 2.0, dwell: 1.0}

    # (c) once the tray is presented: lift the cube, carry it over the plate, set it down there
    - name: place_cube
      wait_for: [present_tray]
      goal:
        frame: tray
      teach:
        waypoints:
          - {frame: cube, position: [0.01, -0.045, 0.12], duration: 3.5, dwell: 0.5}
          - {position: [0.028, -0.032, 0.131], duration: 4.5, dwell: 0.5}
          - {position: [0.028, -0.032, 0.064], duration: 3.5, dwell: 1.0}

    # (d) open the hand and move it up and away from the tray
    - name: release_cube
      goal:
        frame: tray
      teach:
        waypoints:
          - {position: [0.028, -0.032, 0.064], hand: pinch_open, duration: 2.0, dwell: 0.5}
          - {position: [0.028, -0.032, 0.151], duration: 3.5, dwell: 0.5}
          - {position: [-0.008, -0.199, 0.201], duration: 3.0, dwell: 0.5}

    # (g) the final posture (the home pose)
    - name: final
      goal:
        frame: world
      teach:
        waypoints:
          - {position: [0.55, -0.25, 0.95], quat: [0.5, -0.5, 0.5, 0.5], hand: open, duration: 9.0, dwell: 2.0}

checks:
  - name: cube lifted
    lifted: {object: cube, during: right.place_cube, height: 0.03, slip: 0.03}
  - name: tray held steady
    still: {object: tray, frame: world, during: [right.place_cube, right.release_cube], position: 0.015, angle_deg: 5}
  - name: cube placed on the tray
    placed: {object: cube, frame: tray, after: right.release_cube, position: 0.03, yaw_deg: 20, height: 0.01}
  - name: cube still while the tray is set down
    still: {object: cube, frame: tray, during: [left.set_down, left.release_tray], position: 0.01, angle_deg: 10}
  - name: tray on the table
    placed: {object: tray, frame: world, after: left.release_tray, position: 0.03, yaw_deg: 20, height: 0.01}
  - name: cube on the tray at the end
    resting_on: {object: cube, support: tray}
  - name: arms at the final posture
    at_goal: {steps: [left.final, right.final], position: 0.02, angle_deg: 10}
