# A task in a scene that is the Darias plus a table and a box (box_scene.xml): no cutting, nothing
# held; one short step of the left arm (tests/test_any_scene.py).
version: 1
name: box_reach
scene:
  model: box_scene.xml
  objects:
    box: {body: box, randomize: {x: [0.50, 0.60], y: [0.15, 0.25]}}

initial_posture:
  left: {hand: open}

arms:
  left:
    - name: over_box
      goal: {frame: box}
      teach:
        waypoints:
          - {position: [0.0, 0.0, 0.16], duration: 5.0, dwell: 1.0}
          - {position: [0.03, 0.02, 0.13], duration: 3.0, dwell: 1.0}
