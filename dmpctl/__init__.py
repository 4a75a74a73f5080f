"""dmpctl: teach a two-armed robot a multi-step task, one dynamical movement primitive per step.

Layers, data flowing one way (task file -> recordings -> primitives -> execution -> logs):

- ``dmpctl.maths`` and ``dmpctl.dmp``: pure numpy maths (rotations, DMPs); no MuJoCo, no YAML.
- ``dmpctl.robot`` and ``dmpctl.sim``: the simulated Darias (MuJoCo + Pinocchio) and its
  1 kHz controller; no YAML.
- ``dmpctl.task``: task files, recordings, teaching, learning and execution.
- ``dmpctl.cli``: a thin typer layer over the above.
"""

__version__ = "0.1.0"
