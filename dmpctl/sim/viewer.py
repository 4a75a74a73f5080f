"""MuJoCo's passive viewer, opened and closed so that the process exits cleanly.

``viewer.close()`` only asks the viewer's render thread to stop; if the interpreter exits before
that thread has torn the window down, GLFW's ``atexit`` terminate races it and the process
segfaults (seen with ``dmpctl serve --viewer`` on Xvfb: exit code -11 after a clean stop). So
:func:`open_viewer` notes the threads the viewer started and :func:`close_viewer` joins them.
"""

from __future__ import annotations

import threading
from typing import Any

import mujoco


def open_viewer(model: mujoco.MjModel, data: mujoco.MjData, **options: Any) -> Any:
    """``mujoco.viewer.launch_passive(model, data, **options)``, remembering its threads."""
    import mujoco.viewer

    before = set(threading.enumerate())
    viewer = mujoco.viewer.launch_passive(model, data, **options)
    viewer._dmpctl_threads = set(threading.enumerate()) - before  # its render thread
    return viewer


def close_viewer(viewer: Any, timeout: float = 5.0) -> None:
    """Close the window and wait for the viewer's threads to end."""
    viewer.close()
    for thread in getattr(viewer, "_dmpctl_threads", ()):
        thread.join(timeout=timeout)
