"""Cutting the eggplant: depth grows with blade force and sliding; the weld between the halves
releases at full depth; cut-through is checked physically by lifting one half."""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from shipped_scene import BLADE_POINT, load_shipped, shipped_cutting, task_start  # noqa: E402

from dmpctl.sim import ExecuteReference, SetFingers, Simulation  # noqa: E402
from dmpctl.sim.cutting import DEPTH_SLOT, CuttingModel  # noqa: E402
from dmpctl.sim.scripted import (  # noqa: E402
    WRAP_PRESHAPE,
    WRAP_SQUEEZE,
    Cutter,
    concatenate,
    minimum_jerk_reference,
    move_tcp,
    top_grasp_pose,
)

TABLE_TOP = 0.75


@pytest.fixture(scope="module")
def ready_to_cut():
    """Task start, the left hand holding the eggplant on the table, the knife above the cut."""
    sim = task_start()
    d = sim.data
    eggplant = d.body("eggplant")
    grasp_p, grasp_q = top_grasp_pose(eggplant.xpos.copy(), eggplant.xmat.reshape(3, 3).copy())
    sim.submit(SetFingers("left", WRAP_PRESHAPE, 0.5))
    move_tcp(sim, "left", grasp_p + [0.0, 0.0, 0.10], grasp_q, 2.0)
    move_tcp(sim, "left", grasp_p, grasp_q, 1.5)
    sim.submit(SetFingers("left", WRAP_SQUEEZE, 1.0))
    sim.run(1.3)
    cutter = Cutter(sim, BLADE_POINT)
    cut = d.site(sim.model.site("eggplant_cut_plane").id).xpos.copy()
    move_tcp(sim, "right", cutter.tcp_for(cut + [0.0, 0.0, 0.05]), cutter.quaternion, 1.5)
    assert not sim.events
    return sim.get_state(), sim.controller.finger_target.copy(), grasp_p, grasp_q


def _stroke(sim: Simulation, cutter: Cutter, goal_z: float, travel: float, duration: float,
            passes: int = 1) -> float:
    """Down onto the cut, ``passes`` slides of ``travel`` along the blade (forth, back, ...)
    pressing toward ``goal_z`` (edge height), up again. Returns the largest normal force, N."""
    d = sim.data
    cut = d.site(sim.model.site("eggplant_cut_plane").id).xpos.copy()
    top = cut[2] + 0.03
    q = cutter.quaternion
    back = cutter.tcp_for(np.array([cut[0] - travel / 2, cut[1], top]))
    start = cutter.tcp_for(np.array([cut[0] - travel / 2, cut[1], goal_z]))
    end = cutter.tcp_for(np.array([cut[0] + travel / 2, cut[1], goal_z]))
    lift = cutter.tcp_for(np.array([cut[0] + travel / 2, cut[1], top + 0.02]))
    p, _ = sim.tcp_pose("right")
    slides = [minimum_jerk_reference(*((start, q, end, q) if k % 2 == 0 else (end, q, start, q)), duration)
              for k in range(passes)]
    if passes % 2 == 0:
        lift = cutter.tcp_for(np.array([cut[0] - travel / 2, cut[1], top + 0.02]))
    last = end if passes % 2 else start
    reference = concatenate([minimum_jerk_reference(p, q, back, q, 0.6), minimum_jerk_reference(back, q, start, q, 0.5),
                             *slides, minimum_jerk_reference(last, q, lift, q, 0.5)])
    sim.submit(ExecuteReference("right", reference))
    peak = 0.0
    for _ in range(len(reference) + 300):
        sim.step()
        peak = max(peak, sim.cutting.last_normal_force)
    return peak


def _lift_one_half(sim: Simulation, grasp_p: np.ndarray, grasp_q: np.ndarray) -> tuple[float, float]:
    """Open the left hand and take it away, then lift the held half ("eggplant") by an upward
    force of 1.6 times its weight for 0.3 s: how far each half rose, m."""
    d, m = sim.data, sim.model
    sim.submit(SetFingers("left", np.zeros(15), 0.3))
    sim.run(0.4)
    move_tcp(sim, "left", grasp_p + [0.0, 0.0, 0.20], grasp_q, 1.0)
    kept = m.body("eggplant").id
    z_kept, z_end = d.body("eggplant").xpos[2], d.body("eggplant_end").xpos[2]
    lift = 1.6 * m.body_mass[kept] * -m.opt.gravity[2]
    for _ in range(300):
        d.xfrc_applied[kept, 2] = lift
        sim.step()
    d.xfrc_applied[kept] = 0.0
    return d.body("eggplant").xpos[2] - z_kept, d.body("eggplant_end").xpos[2] - z_end


def _restore(sim_state) -> tuple[Simulation, Cutter]:
    state, fingers, *_ = sim_state
    sim = load_shipped()
    sim.set_state(state, finger_targets=fingers)
    return sim, Cutter(sim, BLADE_POINT)


def _knife_in_hand(sim: Simulation) -> np.ndarray:
    d = sim.data
    tcp = sim.index.tcp_site[1]
    return d.site_xmat[tcp].reshape(3, 3).T @ (d.body("knife").xpos - d.site_xpos[tcp])


def test_a_stroke_with_force_and_travel_cuts_through_and_the_halves_part(ready_to_cut):
    sim, cutter = _restore(ready_to_cut)
    knife_before = _knife_in_hand(sim)
    peak = _stroke(sim, cutter, goal_z=TABLE_TOP - 0.005, travel=0.18, duration=1.2, passes=3)
    assert peak > 10.0
    assert sim.cutting.cut_through and sim.cutting.depth == pytest.approx(sim.cutting.full_depth)
    assert not sim.data.eq_active[sim.model.equality("eggplant_cut").id]
    # The right hand kept the knife through the stroke.
    assert np.linalg.norm(_knife_in_hand(sim) - knife_before) < 0.005
    kept, end = _lift_one_half(sim, *ready_to_cut[2:])
    assert kept > 0.03, f"the lifted half rose {kept * 1e3:.0f} mm"
    assert abs(end) < 0.005, f"the cut-off end followed by {end * 1e3:.0f} mm"
    assert not sim.events


def test_a_light_short_stroke_does_not_cut_through(ready_to_cut):
    sim, cutter = _restore(ready_to_cut)
    cut_z = sim.data.site(sim.model.site("eggplant_cut_plane").id).xpos[2]
    _stroke(sim, cutter, goal_z=cut_z + 0.022 - 0.005, travel=0.05, duration=0.5)
    assert 0.0 < sim.cutting.depth < 0.5 * sim.cutting.full_depth
    assert not sim.cutting.cut_through
    kept, end = _lift_one_half(sim, *ready_to_cut[2:])
    assert kept > 0.01 and end > 0.5 * kept, (kept, end)  # still one piece: the end comes along


def test_repeated_strokes_deepen_the_cut_until_through(ready_to_cut):
    sim, cutter = _restore(ready_to_cut)
    depths = []
    for _ in range(3):
        # each aims 5 mm below the table top, as a person pressing the blade down would
        _stroke(sim, cutter, goal_z=TABLE_TOP - 0.005, travel=0.12, duration=1.0)
        depths.append(sim.cutting.depth)
        if sim.cutting.cut_through:
            break
    assert len(depths) >= 2, "a single taught stroke should not be enough (paper, 5.4)"
    assert np.all(np.diff(depths) > 0) and sim.cutting.cut_through


def test_cut_depth_and_weld_survive_a_state_restore():
    sim = load_shipped()
    state0 = sim.get_state()
    sim.data.userdata[DEPTH_SLOT] = 0.02
    sim.run(0.01)  # the kerf follows the depth
    kerf, kerf_body = sim.model.geom("eggplant_kerf").id, sim.model.body("eggplant_kerf").id
    z_cut = sim.model.body_pos[kerf_body, 2]
    saved = sim.get_state()
    sim.data.eq_active[sim.model.equality("eggplant_cut").id] = 0
    sim.set_state(state0)
    assert sim.cutting.depth == 0.0 and sim.model.body_pos[kerf_body, 2] > z_cut
    sim.set_state(saved)
    assert sim.cutting.depth == pytest.approx(0.02) and not sim.cutting.cut_through
    assert sim.model.body_pos[kerf_body, 2] == pytest.approx(z_cut)
    # A full-depth state restores the released weld and a kerf the blade no longer meets.
    sim.data.userdata[DEPTH_SLOT] = sim.cutting.full_depth
    sim.data.eq_active[sim.model.equality("eggplant_cut").id] = 0
    through = sim.get_state()
    sim.set_state(state0)
    sim.set_state(through)
    assert sim.cutting.cut_through and sim.model.geom_contype[kerf] == 0


def test_the_cutting_cross_product_is_numpys_to_the_bit():
    from dmpctl.sim.cutting import _cross

    rng = np.random.default_rng(11)
    for _ in range(2000):
        a, b = rng.normal(size=(2, 3)) * 10.0 ** rng.uniform(-4, 4, size=(2, 1))
        assert np.array_equal(_cross(a, b), np.cross(a, b))


def test_without_a_cutting_spec_nothing_of_a_cut_is_required():
    """A scene without a cuttable object (here: the shipped one, no spec) loads and steps;
    ``sim.cutting`` is None and the blade on the kerf cuts nothing."""
    sim = Simulation.load()
    assert sim.cutting is None
    state = sim.get_state()
    sim.run(0.05)
    sim.set_state(state)
    assert sim.data.userdata[DEPTH_SLOT] == 0.0


def test_a_spec_that_does_not_fit_the_scene_is_refused_by_name():
    import dataclasses

    spec = shipped_cutting()
    model = load_shipped().model
    for change, message in (({"kerf_geom": "nope"}, "kerf: the scene has no geom 'nope'"),
                            ({"sensor": "right_tcp_pos"}, "must be a contact sensor"),
                            ({"kerf_geom": "eggplant_body"}, "must be in a body of its own"),
                            ({"edge_site": "nope"}, "edge: the scene has no site 'nope'")):
        with pytest.raises(ValueError, match=message):
            CuttingModel(model, mujoco.MjData(model), dataclasses.replace(spec, **change))


def test_only_the_sliding_part_of_the_edges_motion_cuts() -> None:
    """|v_slide| drops the velocity's normal component: pressing straight in slides (and cuts)
    nothing, sawing along the surface slides at its full speed, an oblique motion at its
    tangential part."""
    from dmpctl.sim.cutting import sliding_speed

    normal = np.array([0.0, 0.6, 0.8])
    tangent = np.array([1.0, 0.0, 0.0])
    assert sliding_speed(-0.3 * normal, normal) == pytest.approx(0.0, abs=1e-15)
    assert sliding_speed(0.25 * tangent, normal) == pytest.approx(0.25)
    assert sliding_speed(0.3 * tangent - 0.4 * normal, normal) == pytest.approx(0.3)


@pytest.mark.parametrize("rolls", [False, True], ids=["shipped", "without rolling friction"])
def test_a_cut_eggplant_set_rolling_on_the_board_stops(rolls) -> None:
    """The eggplant is a capsule: under condim 3 a push sets it rolling on (33 mm in a second from
    0.05 m/s; the released eggplant rolled off the board in 9 of 50 placements). The board's
    rolling friction (condim 6, 0.002 m) stops it within v^2 / 2a = 1.4 mm (a = 0.002 g / r,
    0.9 m/s^2; measured 1.3 mm)."""
    import mujoco

    sim = load_shipped()
    m, d = sim.model, sim.data
    board = m.geom("cutting_board").id
    if rolls:
        m.geom_condim[board], m.geom_friction[board, 2] = 3, 0.0001
    top = d.geom_xpos[board][2] + m.geom_size[board][2]
    radius = m.geom_size[m.geom("eggplant_body").id][0]
    start = np.array([*d.xpos[m.body("cutting_board").id][:2], top + radius])
    sim.place_body("eggplant", start, d.xquat[m.body("eggplant").id].copy())  # its axis along the world's y
    sim.run(0.3)  # settle
    speed = 0.05
    for body in sim.welded_bodies("eggplant"):  # rolling along x, without slip: omega_y = v / r
        dof = m.jnt_dofadr[m.body_jntadr[body]]
        d.qvel[dof:dof + 6] = [speed, 0.0, 0.0, 0.0, speed / radius, 0.0]
    mujoco.mj_forward(m, d)
    x0 = d.xpos[m.body("eggplant").id][0]
    sim.run(1.0)
    travelled = d.xpos[m.body("eggplant").id][0] - x0
    if rolls:
        assert travelled > 0.025, travelled
    else:
        assert 0.0 < travelled < 0.0014, travelled  # v^2 / 2a; at 0.0017 m it rolls 1.44 mm
        assert abs(d.qvel[m.jnt_dofadr[m.body_jntadr[m.body("eggplant").id]]]) < 1e-3
