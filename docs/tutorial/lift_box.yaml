# The tutorial's task (docs/writing-a-task.md): the left hand picks a 5 cm box up from the table,
# puts it down on the pad, lets go and moves up.
version: 1
name: lift_box
description: Pick the 5 cm box up with the left hand, put it down on the pad, let go.

scene:
  model: scene.xml            # relative to this file
  table_height: 0.75
  workspace: {x: [0.30, 0.80], y: [-0.35, 0.35]}
  objects:
    box:                      # frame at the box's centre
      body: box
      randomize: {x: [0.52, 0.60], y: [0.15, 0.23], yaw_deg: [-15, 15]}
    pad:                      # frame at the pad's centre, 5 mm below its top
      body: pad
      randomize: {x: [0.50, 0.60], y: [-0.05, 0.05], yaw_deg: [-15, 15]}

initial_posture:
  left: {hand: open}

# Fingers down, the box pinched between the finger pads (index, middle) and the thumb (docs/writing-a-task.md).
hand_shapes:
  pinch_open: {thumb: [0, 0.0, 0.0], index: [0, 0.0, 0.7], middle: [0, 0.0, 0.7], ring: 0.9, little: 0.9}
  pinch:      {thumb: [0, 0.8, 0.5], index: [0, 0.6, 0.7], middle: [0, 0.6, 0.7], ring: 0.9, little: 0.9}

defaults:
  speed: 2.0
  dmp: {n_basis: 30, orientation: so3, forcing_scaling: none}

teacher: {seed: 7, timing_jitter: 0.12, tremor: 0.0005, drift: 0.003}

arms:
  left:
    - name: grasp
      goal: {frame: box}
      teach:
        waypoints:   # box frame; rpy [0, 180, 90]: fingers down, palm toward -y (finger pads on the box's +y side, thumb on its -y side)
          - {frame: world, position: [0.60, 0.20, 1.00], quat: [0.5, 0.5, 0.5, -0.5], duration: 1.5}   # up from home first
          - {position: [-0.03, 0.025, 0.20], rpy_deg: [0, 180, 90], hand: pinch_open, duration: 3.0, dwell: 0.5}
          - {position: [-0.03, 0.025, 0.065], duration: 3.0, dwell: 0.5}
          - {position: [-0.03, 0.025, 0.065], hand: pinch, duration: 1.5, dwell: 0.5}
    - name: place
      goal: {frame: pad}
      teach:
        waypoints:
          - {frame: box, position: [-0.03, 0.025, 0.165], duration: 3.0}
          - {position: [-0.03, 0.025, 0.19], duration: 3.5}
          - {position: [-0.03, 0.025, 0.09], duration: 3.0, dwell: 0.5}
    - name: release
      goal: {frame: pad}
      teach:
        waypoints:
          - {position: [-0.03, 0.025, 0.09], hand: pinch_open, duration: 1.5, dwell: 0.5}
          - {position: [-0.03, 0.025, 0.20], duration: 3.0}
          - {position: [-0.03, 0.025, 0.20], duration: 4.5, dwell: 0.5}

checks:
  - name: lifted
    lifted: {object: box, during: left.place, height: 0.03, slip: 0.03}
  - name: on the pad
    resting_on: {object: box, support: pad}
  - name: placed where taught
    placed: {object: box, frame: pad, after: left.release, position: 0.03, yaw_deg: 180, height: 0.01}
  - name: let go
    contact: {between: [box, left_hand], touching: false}
  - name: hand up
    at_goal: {steps: [left.release]}
