"""Seeing what happened: figures (matplotlib), Rerun logging, rendered snapshots and videos.

Every heavy library (matplotlib, rerun, mujoco, imageio) is imported inside the functions that
use it, so importing ``dmpctl.viz`` (or the CLI) stays cheap.

- :mod:`dmpctl.viz.figures`: the paper's Fig. 6, per-step plots, recordings against each other.
- :mod:`dmpctl.viz.rerun_log`: :class:`~dmpctl.viz.rerun_log.RerunLogger`, buffered 1 kHz logging.
- :mod:`dmpctl.viz.render`: offscreen snapshots and MP4 videos of the MuJoCo scene.
"""
