"""A person teaches a step in MuJoCo's viewer: ``dmpctl record TASK --teacher viewer``.

The arm is in gravity compensation and moves only by the forces the person applies with the
mouse, MuJoCo's perturbations (``docs/task-files.md``, "Teaching a step in the viewer"):

- The viewer opens on the teaching view (:func:`set_teaching_view`): a free camera in front of
  the robot, 1.6 m from the taught hand and 25 degrees above it, the hand at the centre of the
  window; the viewer's side panels are hidden (Tab and Shift+Tab show them).
- Double-click a body (the hand, the forearm) to select it; Ctrl + right-drag pulls the point
  you clicked towards the pointer (a spring force, in the vertical plane facing the camera;
  with Shift in the horizontal plane), Ctrl + left-drag turns the body (a torque). The viewer
  writes the force into ``data.xfrc_applied`` at every ``sync()``; releasing the button lets go.
- The scene is frozen until the recording starts, so the demonstration starts exactly where the
  step before it ended. The first Ctrl-drag starts the recording (or Space, to start without
  pulling); Space pauses it (the scene freezes again, so a resumed recording goes on without a
  jump) and resumes it; Enter, or closing the window, ends the demonstration.
- Keys 6-9 set hand shapes (6 opens the hand, 7-9 the task's first other shapes), Up and Down
  close and open the hand a little; a hand command is part of the demonstration.

The viewer's own state edits (Backspace resets the simulation, keyframes, joint sliders,
equality toggles) would teleport the robot: they are undone while teaching.

Physics runs in the calling thread, at 1 kHz on the wall clock (a 16 ms frame: keys, the ticks
due, ``sync()``); the viewer's render thread only queues keys, which the loop acts on, and the
ticks' states and forces are recorded as the scripted teacher's are.
"""

from __future__ import annotations

import os
import queue
import re
import threading
import time as wallclock
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from dmpctl.errors import DmpctlError
from dmpctl.robot.contract import CONTROL_RATE_HZ
from dmpctl.task.schema import TEACH_DURATION_RANGE, Step, Task

if TYPE_CHECKING:  # MuJoCo is imported by the functions that open the viewer
    from dmpctl.sim import Simulation

#: The teaching view: a free camera looking at the taught hand's palm from in front of the robot.
VIEW_DISTANCE = 1.6  # m from the palm
VIEW_AZIMUTH = 180.0  # deg: the camera looks along -x, at the robot's front
VIEW_ELEVATION = -25.0  # deg: from above

VIEWER_KEYS = ("double-click the hand, then Ctrl + right-drag pulls it (Ctrl + left-drag turns it); the first drag "
               "starts the recording (or Space); Space pauses/resumes; Enter (or closing the window) finishes; "
               "6 opens the hand, 7-9 the task's first hand shapes, Up/Down close/open a little")

_SPACE, _ENTER, _KEYPAD_ENTER, _UP, _DOWN = 32, 257, 335, 265, 264
_FRAME_S = 0.016  # the loop's period: keys, a batch of ticks, sync
_MAX_TICKS_PER_FRAME = 64  # catching up after a slow frame, at most this many ticks at once


def require_display() -> None:
    """The viewer needs a display: say so in one line before anything is simulated."""
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise DmpctlError("--teacher viewer needs a display (DISPLAY is not set): use --teacher scripted, or run under Xvfb")


def set_teaching_view(cam: Any, sim: Simulation, side: str) -> None:
    """Point a ``mujoco.MjvCamera`` at ``side``'s palm from the teaching view (module doc): the
    palm is drawn at the centre of the viewer's 3D view, whatever the window's size."""
    import mujoco

    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.fixedcamid, cam.trackbodyid = -1, -1
    cam.lookat[:] = sim.data.site_xpos[sim.index.palm_site[sim.index.side_index(side)]]
    cam.distance, cam.azimuth, cam.elevation = VIEW_DISTANCE, VIEW_AZIMUTH, VIEW_ELEVATION


def _check_window() -> None:
    """Open (and close) a hidden GLFW window: without this, a display that cannot give an OpenGL
    window makes the viewer's thread end the process with "ERROR: could not create window"."""
    import glfw

    display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    reporting, initialised = glfw.ERROR_REPORTING, False
    glfw.ERROR_REPORTING = "raise"
    try:
        initialised = bool(glfw.init())
        if not initialised:
            raise DmpctlError(f"--teacher viewer: GLFW cannot start on display {display}")
        glfw.window_hint(glfw.VISIBLE, glfw.FALSE)
        window = glfw.create_window(32, 32, "dmpctl", None, None)
        if not window:
            raise DmpctlError(f"--teacher viewer: cannot open an OpenGL window on display {display}")
        glfw.destroy_window(window)
    except glfw.GLFWError as error:  # "(65542) b'GLX: GLX extension not found'"
        message = re.sub(r"^\(\d+\) b(['\"])(.*)\1$", r"\2", str(error))
        raise DmpctlError(f"--teacher viewer: cannot open an OpenGL window on display {display}: {message}") from None
    finally:
        glfw.ERROR_REPORTING = reporting
        if initialised:
            glfw.default_window_hints()
            glfw.terminate()


class _Guard:
    """Undoes what the viewer's UI writes into the data besides the perturbation: a reset
    (Backspace), a keyframe, a joint slider or an equality toggle would teleport the robot."""

    def __init__(self, sim: Simulation) -> None:
        self.sim, self.warned = sim, False
        self._state = np.empty(0)
        self._applied = np.empty(0)

    def before_sync(self) -> None:
        self._state = self.sim.get_state()
        self._applied = self.sim.data.xfrc_applied.copy()

    def after_sync(self) -> None:
        import mujoco

        d = self.sim.data
        applied = d.xfrc_applied.copy()  # the perturbation: the one input the viewer may give
        d.xfrc_applied[:] = self._applied
        if not np.array_equal(self.sim.get_state(), self._state):
            mujoco.mj_setState(self.sim.model, d, self._state, mujoco.mjtState.mjSTATE_INTEGRATION)
            mujoco.mj_forward(self.sim.model, d)
            if not self.warned:
                print("note: the viewer's reset, keyframes, sliders and equality toggles are undone while teaching: "
                      "the arm moves by your forces only", flush=True)
                self.warned = True
        d.xfrc_applied[:] = applied


class _Overlay:
    """The state and the keys, drawn over the view. On a thread of its own: ``set_texts`` waits
    for the render thread's next frame (150 ms with software OpenGL), the physics must not."""

    def __init__(self, viewer: Any, label: str) -> None:
        self.viewer, self.label = viewer, label
        self._statuses: queue.Queue[str | None] = queue.Queue()
        self._thread = threading.Thread(target=self._run, name="dmpctl-viewer-overlay", daemon=True)
        self._thread.start()

    def show(self, status: str) -> None:
        self._statuses.put(status)

    def close(self) -> None:
        self._statuses.put(None)
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        import mujoco

        while (status := self._statuses.get()) is not None:
            while not self._statuses.empty():  # only the latest matters
                status = self._statuses.get()
                if status is None:
                    return
            try:
                self.viewer.set_texts((mujoco.mjtFontScale.mjFONTSCALE_100, mujoco.mjtGridPos.mjGRID_TOPLEFT,
                                       f"{self.label}\ndrag\nrecording\nfinish\nhand",
                                       f"{status}\ndouble-click the hand, then Ctrl + right-drag (Ctrl + left-drag turns)\n"
                                       "Space starts / pauses\nEnter, or close the window\n6 open, 7-9 shapes, Up/Down close/open"))
            except Exception:  # the viewer is closing: nothing to draw on
                return


def teach_in_viewer(task: Task, sim: Simulation, side: str, step: Step, finger_targets: dict[str, np.ndarray],
                    new_recorder: Callable[[], Any]) -> tuple[Any, np.ndarray, dict, dict]:
    """A person teaches ``side``.``step`` in MuJoCo's passive viewer (module doc).

    ``new_recorder()`` makes the step's recorder (a ``StepRecorder``: ``before_tick``,
    ``after_tick``, ``n``); returns it, the hand's last finger targets, no lag and the teacher's
    ``extra`` (what was dragged, the view, the pauses).
    """
    import mujoco

    from dmpctl.sim import GravityCompensation, SetFingers
    from dmpctl.sim.viewer import close_viewer, open_viewer

    require_display()
    try:
        import mujoco.viewer  # noqa: F401  (is the viewer there: glfw and a GLFW library)
    except (ImportError, RuntimeError) as error:  # no glfw package, or no GLFW library
        raise DmpctlError(f"--teacher viewer: the MuJoCo viewer is not available ({error})") from None
    _check_window()

    keys: queue.Queue[int] = queue.Queue()
    shapes = [task.hand_shape("open"), *(task.hand_shape(n) for n in task.hand_shapes if n != "open")]
    fingers = finger_targets[side].copy()
    recorder: Any = None
    recording, finished, pauses = False, False, 0
    paced_from: tuple[float, int] | None = None  # (wall clock, recorded ticks) since when ticks are paced
    dragged: list[str] = []
    label = f"{side}.{step.name}"
    sim.submit(GravityCompensation(side, record=False))  # takes effect at the first tick
    try:
        viewer = open_viewer(sim.model, sim.data, key_callback=keys.put, show_left_ui=False, show_right_ui=False)
    except Exception as error:  # display refused after the check: one line, no traceback
        raise DmpctlError(f"--teacher viewer: cannot open the viewer ({error})") from None
    with viewer.lock():
        set_teaching_view(viewer.cam, sim, side)
    print(f"teaching {label} in the viewer: {VIEWER_KEYS}", flush=True)

    def start() -> None:
        nonlocal recorder, recording, paced_from
        if recorder is None:
            recorder = new_recorder()
            # state_start is the step's start state itself: the person's pull is this tick's input
            applied = sim.data.xfrc_applied.copy()
            sim.data.xfrc_applied[:] = 0.0
            recorder.before_tick()
            sim.data.xfrc_applied[:] = applied
            print(f"recording {label}" + (f" (dragging {dragged[-1]})" if dragged else ""), flush=True)
        else:
            print(f"recording {label} again at {recorder.n / CONTROL_RATE_HZ:.1f} s", flush=True)
        recording, paced_from = True, None

    guard, overlay = _Guard(sim), _Overlay(viewer, label)
    shown, was_selected = "", 0
    try:
        with viewer:
            while viewer.is_running() and not finished:
                frame_start = wallclock.perf_counter()
                while not keys.empty():
                    key = keys.get()
                    if key == _SPACE:
                        if recording:
                            recording, pauses = False, pauses + 1
                            print(f"paused {label} at {recorder.n / CONTROL_RATE_HZ:.1f} s (Space resumes, Enter finishes)", flush=True)
                        else:
                            start()
                    elif key in (_ENTER, _KEYPAD_ENTER):
                        finished = True
                    elif 54 <= key <= 57 and key - 54 < len(shapes):  # digits 6-9
                        fingers = shapes[key - 54]
                        sim.submit(SetFingers(side, fingers, 0.8))
                    elif key in (_UP, _DOWN):  # Up closes, Down opens: the flexion joints by 0.1 rad
                        fingers = fingers.copy()
                        flexion = np.r_[1:15:3, 2:15:3]
                        fingers[flexion] = np.clip(fingers[flexion] + (0.1 if key == _UP else -0.1), 0.0, 1.4)
                        sim.submit(SetFingers(side, fingers, 0.3))
                if finished:
                    break
                with viewer.lock():
                    active, selected = int(viewer.perturb.active), int(viewer.perturb.select)
                movable = selected > 0 and sim.model.body_weldid[selected] != 0  # not fixed to the world
                if selected != was_selected and selected > 0:
                    print(f"selected {sim.model.body(selected).name}: " +
                          ("Ctrl + right-drag pulls it" if movable else "it is fixed, double-click the hand"), flush=True)
                was_selected = selected
                if active and movable:
                    body = sim.model.body(selected).name
                    if not dragged or dragged[-1] != body:
                        dragged.append(body)
                    if not recording:
                        start()
                if recording:
                    if paced_from is None:  # one tick, then the clock: a first tick may take a second (numba's cache loads)
                        recorder.before_tick()
                        sim.step()
                        recorder.after_tick()
                        paced_from = (wallclock.perf_counter(), recorder.n)
                    # as many ticks as keep the simulation on the wall clock (sleep oversleeps)
                    due = paced_from[1] + int((wallclock.perf_counter() - paced_from[0]) * CONTROL_RATE_HZ) - recorder.n
                    for _ in range(min(max(due, 0), _MAX_TICKS_PER_FRAME)):
                        recorder.before_tick()
                        sim.step()
                        recorder.after_tick()
                    if due > _MAX_TICKS_PER_FRAME:  # slower than real time: go on from now, no backlog
                        paced_from = (wallclock.perf_counter(), recorder.n)
                status = ("waiting: the scene is frozen until you drag (or press Space)" if recorder is None else
                          "recording" if recording else f"paused at {recorder.n / CONTROL_RATE_HZ:.1f} s")
                if status != shown:
                    overlay.show(status)
                    shown = status
                guard.before_sync()
                viewer.sync()
                guard.after_sync()
                wallclock.sleep(max(0.0, _FRAME_S - (wallclock.perf_counter() - frame_start)))
    finally:
        overlay.close()
        close_viewer(viewer)  # the window closed (by ``with``) and its render thread waited for
    if recorder is None:
        raise DmpctlError(f"{label}: the demonstration ended before anything was recorded (drag the hand, or press Space, to start it)")
    duration = recorder.n / CONTROL_RATE_HZ
    print(f"finished {label}: {duration:.1f} s recorded", flush=True)
    low, high = TEACH_DURATION_RANGE
    if not low <= duration <= high:
        print(f"note: the demonstration lasted {duration:.1f} s; the paper's were {low:g}-{high:g} s")
    view = {"distance": VIEW_DISTANCE, "azimuth": VIEW_AZIMUTH, "elevation": VIEW_ELEVATION}
    return recorder, fingers, {}, {"teacher": {"person": True, "dragged": dragged, "pauses": pauses, "view": view}}
