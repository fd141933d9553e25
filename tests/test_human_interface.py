"""The human-machine interface (Eq. 28) and the human's prescribed motion (paper section 4.2)."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from conftest import random_state

import exo_pin
from exo_pin import constrained as K
from exo_pin import human as H
from exo_pin import interface as I
from exo_pin import phases as P

DT = 1e-4  # simulation step [s]; the human grid spacing is DT / 2


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def lsp_motion(exo):
    """The paper's LSP motion over 1 s (the first quarter period, from rest)."""
    return H.HumanMotion.from_paper(exo, "LSP", duration=1.0, dt=DT)


@pytest.fixture(scope="module")
def dsp_motion(exo):
    """The paper's DSP motion over one full period (4 s), right sole 0.10 m ahead."""
    return H.HumanMotion.from_paper(exo, "DSP", duration=4.0, dt=DT)


def _joint_position(exo, q, joint: str) -> np.ndarray:
    pin.forwardKinematics(exo.model, exo.data, q)
    return exo.data.oMi[exo.model.getJointId(joint)].translation[:2].copy()


def _planar_frame(exo, name: str) -> tuple[float, float, float]:
    oMf = exo.data.oMf[exo.frame_id(name)]
    return oMf.translation[0], oMf.translation[1], math.atan2(oMf.rotation[1, 0], oMf.rotation[0, 0])


# ----------------------------------------------------------------------------- interface
def test_interaction_components_follow_the_interaction_frames():
    """Nine components, (Fx, Fy, Tz) per frame in INTERACTION_FRAMES order."""
    assert I.INTERACTION_COMPONENTS == (
        "back.Fx",
        "back.Fy",
        "back.Tz",
        "l_cuff.Fx",
        "l_cuff.Fy",
        "l_cuff.Tz",
        "r_cuff.Fx",
        "r_cuff.Fy",
        "r_cuff.Tz",
    )
    assert exo_pin.model.INTERACTION_FRAMES == ("back", "l_cuff", "r_cuff")


def test_interface_defaults_and_uniform():
    """Defaults: 1e4 N/m translational, 500 N m/rad rotational, no damping; uniform() builds the same."""
    p = I.InterfaceParameters()
    np.testing.assert_array_equal(p.stiffness, [1e4, 1e4, 500.0] * 3)
    np.testing.assert_array_equal(p.damping, np.zeros(9))
    assert I.InterfaceParameters.uniform() == p
    u = I.InterfaceParameters.uniform(2e4, 300.0, 50.0, 5.0)
    np.testing.assert_array_equal(u.stiffness, [2e4, 2e4, 300.0] * 3)
    np.testing.assert_array_equal(u.damping, [50.0, 50.0, 5.0] * 3)
    with pytest.raises(ValueError):
        p.stiffness[0] = 1.0  # read-only


def test_wrench_is_zero_when_the_poses_agree(rng):
    """Equal human and exoskeleton poses and velocities give exactly zero force (even with damping)."""
    params = I.InterfaceParameters.uniform(translational_damping=100.0, rotational_damping=10.0)
    x, xd = rng.normal(size=9), rng.normal(size=9)
    np.testing.assert_array_equal(I.interaction_wrench(params, x, xd, x.copy(), xd.copy()), np.zeros(9))


def test_wrench_is_linear_in_the_pose_error_and_pushes_toward_the_human(rng):
    """F = K (x_h - x_e): equal to K e to 1e-12 relative, linear in e, positive when the human is ahead."""
    params = I.InterfaceParameters(stiffness=rng.uniform(100.0, 1e4, 9))
    x_e, zero = rng.normal(size=9), np.zeros(9)
    e1, e2 = rng.uniform(-0.5, 0.5, 9), rng.uniform(-0.5, 0.5, 9)  # |theta errors| < pi: no wrap
    F1 = I.interaction_wrench(params, x_e + e1, zero, x_e, zero)
    F2 = I.interaction_wrench(params, x_e + e2, zero, x_e, zero)
    F12 = I.interaction_wrench(params, x_e + e1 + 0.5 * e2, zero, x_e, zero)
    np.testing.assert_allclose(F1, params.stiffness * e1, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(F12, F1 + 0.5 * F2, rtol=1e-12, atol=1e-9)
    ahead = np.zeros(9)
    ahead[0] = 0.01  # the human's back 1 cm ahead of the exoskeleton's
    F = I.interaction_wrench(I.InterfaceParameters(), ahead, zero, zero, zero)
    assert F[0] == pytest.approx(100.0) and np.count_nonzero(F) == 1, F


def test_wrench_wraps_rotational_errors():
    """Theta differences are wrapped to (-pi, pi]: 2 pi + 0.1 acts as 0.1, -pi acts as +pi; positions never wrap."""
    params = I.InterfaceParameters()
    zero = np.zeros(9)
    x_h = np.zeros(9)
    x_h[2] = 2 * math.pi + 0.1
    x_h[5] = -math.pi
    x_h[8] = -3 * math.pi + 0.2  # = pi + 0.2 - 4 pi -> -pi + 0.2
    x_h[0] = 2 * math.pi  # a translation: not wrapped
    F = I.interaction_wrench(params, x_h, zero, zero, zero)
    np.testing.assert_allclose(F[[2, 5, 8]], 500.0 * np.array([0.1, math.pi, -math.pi + 0.2]), atol=1e-9)
    assert F[0] == pytest.approx(1e4 * 2 * math.pi)
    np.testing.assert_allclose(I.wrap_angle([math.pi, -math.pi, 3 * math.pi, 0.5]), [math.pi] * 3 + [0.5])


def test_wrench_damping_and_disturbance(rng):
    """F = K (x_h - x_e) + B (x_h' - x_e') + D1 to 1e-12 relative; with B = 0 velocities do not matter."""
    K_, B_ = rng.uniform(100.0, 1e4, 9), rng.uniform(0.0, 200.0, 9)
    params = I.InterfaceParameters(K_, B_)
    x_h, x_e = rng.uniform(-1, 1, 9), rng.uniform(-1, 1, 9)
    v_h, v_e, D1 = rng.normal(size=9), rng.normal(size=9), rng.normal(size=9)
    F = I.interaction_wrench(params, x_h, v_h, x_e, v_e, D1)
    np.testing.assert_allclose(F, K_ * (x_h - x_e) + B_ * (v_h - v_e) + D1, rtol=1e-12, atol=1e-9)
    no_damping = I.InterfaceParameters(K_)
    np.testing.assert_array_equal(
        I.interaction_wrench(no_damping, x_h, v_h, x_e, v_e),
        I.interaction_wrench(no_damping, x_h, np.zeros(9), x_e, np.zeros(9)),
    )
    with pytest.raises(exo_pin.ShapeError, match=r"exo_velocities: expected shape \(9,\)"):
        I.interaction_wrench(params, x_h, v_h, x_e, v_e[:3])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (
            {"stiffness": [1e4, 1e4, 0.0] + [1e4, 1e4, 500.0] * 2},
            "InterfaceParameters.stiffness: expected every value > 0, got 0.0 for back.Tz",
        ),
        (
            {"damping": [0.0] * 4 + [-1.5] + [0.0] * 4},
            "InterfaceParameters.damping: expected every value >= 0, got -1.5 for l_cuff.Fy",
        ),
        ({"stiffness": [1e4] * 8 + [math.nan]}, "InterfaceParameters.stiffness: expected finite values"),
        ({"damping": [0.0] * 3}, r"InterfaceParameters.damping: expected shape \(9,\)"),
        ({"stiffness": "stiff"}, "InterfaceParameters.stiffness: expected 9 numbers, got 'stiff'"),
    ],
)
def test_bad_interface_parameters_name_the_field(kwargs, message):
    """Non-positive stiffness, negative damping, NaN, wrong shape: ParameterError naming field and value."""
    with pytest.raises(exo_pin.ParameterError, match=message):
        I.InterfaceParameters(**kwargs)
    with pytest.raises(ValueError):  # also catchable as the built-in
        I.InterfaceParameters(**kwargs)


def test_uniform_rejects_negative_damping():
    """uniform() validates like the constructor."""
    with pytest.raises(
        exo_pin.ParameterError, match=r"damping: expected every value >= 0, got -2\.0 for back\.Tz"
    ):
        I.InterfaceParameters.uniform(rotational_damping=-2.0)


def test_exo_interaction_state_against_frames_and_finite_differences(exo, rng):
    """Poses equal frame_poses (1e-14); velocities equal J v (1e-12) and central differences of the
    poses along pin.integrate(q, +-eps v), eps = 1e-7 (1e-7)."""
    eps = 1e-7
    for _ in range(5):
        q, v = random_state(exo, rng)
        st = I.exo_interaction_state(exo, q, v)
        ref = exo.frame_poses(q, exo_pin.model.INTERACTION_FRAMES)
        np.testing.assert_allclose(st.poses, np.concatenate([ref[f] for f in ref]), atol=1e-14)
        J = np.vstack([exo.planar_jacobian(q, f) for f in exo_pin.model.INTERACTION_FRAMES])
        np.testing.assert_allclose(st.velocities, J @ v, atol=1e-12)
        plus = I.exo_interaction_state(exo, pin.integrate(exo.model, q, eps * v), v).poses
        minus = I.exo_interaction_state(exo, pin.integrate(exo.model, q, -eps * v), v).poses
        fd = (plus - minus) / (2 * eps)
        fd[2::3] = I.wrap_angle(plus[2::3] - minus[2::3]) / (2 * eps)
        np.testing.assert_allclose(st.velocities, fd, atol=1e-7, err_msg="x_e' != d x_e / dt")
    with pytest.raises(exo_pin.ShapeError, match=r"v: expected shape \(9,\), got \(8,\)"):
        I.exo_interaction_state(exo, q, v[:8])


def test_exo_starts_at_the_human_pose_with_zero_force(exo, dsp_motion):
    """DESIGN section 9: the exoskeleton at the human's initial state feels zero interaction force (1e-9 N)."""
    s = dsp_motion.at(0.0)
    st = I.exo_interaction_state(exo, s.q, s.v)
    np.testing.assert_allclose(st.poses, s.poses, atol=1e-13)
    np.testing.assert_allclose(st.velocities, s.velocities, atol=1e-13)
    F = I.interaction_wrench(I.InterfaceParameters(), s.poses, s.velocities, st.poses, st.velocities)
    np.testing.assert_allclose(F, 0.0, atol=1e-9)


# ----------------------------------------------------------------------------- sinusoids
def test_paper_reference_values():
    """Centres are the paper's mapped by PAPER_JOINT_OFFSET; at t = 0 q = centre - 0.2 and q' = 0; period 4 s."""
    lsp, dsp = H.paper_reference("LSP"), H.paper_reference("dsp")
    np.testing.assert_allclose(lsp.center, exo_pin.joints_from_paper([-2, 0.5, -0.3, 0.3, -0.5, 2]), atol=0)
    np.testing.assert_allclose(dsp.center, [-2 + math.pi / 2, 0.5, 0.0], atol=1e-15)
    for ref in (lsp, dsp):
        assert ref.period == pytest.approx(4.0, abs=1e-15)
        r0 = ref.evaluate(0.0)
        assert r0.q.shape == (ref.n,)
        np.testing.assert_allclose(r0.q, ref.center - 0.2, atol=1e-15)
        np.testing.assert_allclose(r0.qd, 0.0, atol=1e-15)
        np.testing.assert_allclose(r0.qdd, 0.2 * (math.pi / 2) ** 2, rtol=1e-14)
        r1 = ref.evaluate(1.0)  # a quarter period: at the centre, fastest
        np.testing.assert_allclose(r1.q, ref.center, atol=1e-15)
        np.testing.assert_allclose(r1.qd, 0.2 * math.pi / 2, rtol=1e-14)
    with pytest.raises(
        exo_pin.UnknownNameError, match="unknown paper reference phase 'RSP'; expected one of: LSP, DSP"
    ):
        H.paper_reference("RSP")


def test_sinusoid_derivatives_against_finite_differences(rng):
    """q' and q'' equal central differences of q and q' (h = 1e-5 s) to 1e-9; array t gives (len(t), n)."""
    ref = H.SinusoidReference(rng.normal(size=4), rng.uniform(0.1, 0.5, 4), 2.3, 0.4)
    t = rng.uniform(0.0, 5.0, 7)
    h = 1e-5
    r, rp, rm = ref.evaluate(t), ref.evaluate(t + h), ref.evaluate(t - h)
    assert r.q.shape == r.qd.shape == r.qdd.shape == (7, 4)
    np.testing.assert_allclose(r.qd, (rp.q - rm.q) / (2 * h), atol=1e-9)
    np.testing.assert_allclose(r.qdd, (rp.qd - rm.qd) / (2 * h), atol=1e-9)
    np.testing.assert_allclose(r.q[3], ref.evaluate(t[3]).q, atol=0)


def test_sinusoid_rejects_bad_values():
    """Mismatched shapes and non-positive frequency raise ParameterError naming the field."""
    with pytest.raises(exo_pin.ParameterError, match=r"SinusoidReference.amplitude: expected shape \(3,\)"):
        H.SinusoidReference([0.0, 0.0, 0.0], [0.1, 0.1])
    with pytest.raises(exo_pin.ParameterError, match="angular_frequency: expected > 0"):
        H.SinusoidReference([0.0], [0.1], angular_frequency=0.0)


# ----------------------------------------------------------------------------- LSP human motion
def test_lsp_motion_is_the_reference_through_the_kinematics(exo, lsp_motion):
    """Every 97th grid sample: q = configuration(reference(t)) (1e-12) and the back/cuff poses equal
    frame poses of that configuration (1e-12 m); the left sole stays at the origin."""
    ref = H.paper_reference("LSP")
    hm = lsp_motion
    assert hm.spacing == DT / 2 and hm.n_samples == 20001 and hm.t_end == pytest.approx(1.0)
    for i in range(0, hm.n_samples, 97):
        t = i * hm.spacing
        r = ref.evaluate(t)
        q = exo.configuration(r.q)
        np.testing.assert_allclose(hm.q[i], q, atol=1e-12, err_msg=f"q at t={t}")
        np.testing.assert_allclose(hm.v[i], np.r_[0.0, 0.0, 0.0, r.qd], atol=1e-12, err_msg=f"v at t={t}")
        poses = exo.frame_poses(q, exo_pin.model.INTERACTION_FRAMES)
        np.testing.assert_allclose(hm.poses[i], np.concatenate(list(poses.values())), atol=1e-12)


def _fd_velocity_error(hm) -> float:
    P = hm.poses
    fd = (P[2:] - P[:-2]) / (2 * hm.spacing)
    return float(np.abs(fd - hm.velocities[1:-1]).max())


def test_lsp_motion_velocities_match_finite_differences_of_poses(lsp_motion):
    """Central differences of the sampled poses (spacing 50 us) equal the stored velocities to 1e-7."""
    assert _fd_velocity_error(lsp_motion) < 1e-7


# ----------------------------------------------------------------------------- DSP human motion
def test_dsp_motion_keeps_both_soles_on_their_targets(exo, dsp_motion):
    """At every grid sample of one period, the left sole is at (0, 0, 0) and the right sole at
    (0.10, 0, 0) to 1e-10 m/rad."""
    model, data = exo.model, exo.data
    l_id, r_id = exo.frame_id("l_sole"), exo.frame_id("r_sole")
    worst = np.zeros(2)
    for q in dsp_motion.q:
        pin.forwardKinematics(model, data, q)
        for k, (fid, target) in enumerate(((l_id, (0.0, 0.0)), (r_id, (0.10, 0.0)))):
            oMf = pin.updateFramePlacement(model, data, fid)
            p, R = oMf.translation, oMf.rotation
            err = max(abs(p[0] - target[0]), abs(p[1] - target[1]), abs(math.atan2(R[1, 0], R[0, 0])))
            worst[k] = max(worst[k], err)
    assert worst.max() <= 1e-10, f"sole residual (left, right) = {worst}"


def test_dsp_motion_velocity_is_constraint_consistent(exo, dsp_motion):
    """J_c(q) v = 0 (both soles fixed) to 1e-10 at every 53rd sample; the independent joints follow the reference."""
    ref = H.paper_reference("DSP")
    hm = dsp_motion
    for i in range(0, hm.n_samples, 53):
        J = K.constraint_kinematics(exo, P.DSP, hm.q[i], hm.v[i]).J
        np.testing.assert_allclose(J @ hm.v[i], 0.0, atol=1e-10, err_msg=f"sample {i}")
        r = ref.evaluate(i * hm.spacing)
        np.testing.assert_allclose(hm.q[i, 3:6], r.q, atol=1e-12)
        np.testing.assert_allclose(hm.v[i, 3:6], r.qd, atol=1e-12)
    assert _fd_velocity_error(hm) < 1e-7


def test_dsp_knee_range_as_design_states(exo, dsp_motion):
    """DESIGN section 9: right ankle 0.10 m ahead keeps the right knee within about 32-40 deg over a
    period (measured 32.4-39.6 deg); feet together gives about 17-40 deg, 0.20 m ahead about 12-50 deg
    (checked to 0.5 deg on a coarser grid)."""
    lo, hi = (math.degrees(x) for x in dsp_motion.knee_flexion_range_rad["right"])
    assert 32.0 <= lo <= 33.0 and 39.0 <= hi <= 40.0, (lo, hi)
    left_lo, left_hi = (math.degrees(x) for x in dsp_motion.knee_flexion_range_rad["left"])
    assert left_lo == pytest.approx(math.degrees(0.3), abs=1e-6) and left_hi == pytest.approx(
        math.degrees(0.7), abs=1e-6
    )
    assert dsp_motion.min_knee_flexion_rad == pytest.approx(math.radians(min(lo, left_lo)), abs=1e-12)
    assert f"right knee {lo:.1f}-{hi:.1f} deg" in repr(dsp_motion)
    for ahead, (want_lo, want_hi) in ((0.0, (17.0, 40.0)), (0.20, (12.0, 50.0))):
        hm = H.HumanMotion.from_paper(
            exo, "DSP", duration=4.0, dt=1e-3, knot_spacing=1e-2, stance_targets={"r_sole": (ahead, 0.0, 0.0)}
        )
        got = [math.degrees(x) for x in hm.knee_flexion_range_rad["right"]]
        np.testing.assert_allclose(got, [want_lo, want_hi], atol=0.5, err_msg=f"right ankle {ahead} m ahead")


def test_dsp_hip_and_back_sway(exo, dsp_motion):
    """DESIGN section 9: the hip sways x from -0.10 to 0.39 m (to 5 mm). The back frame, 0.35 m above the
    hip on a pelvis pitching +-0.6 rad, sways further: x from -0.41 to 0.47 m (to 5 mm)."""
    hip_x = np.array([_joint_position(exo, q, "l_hip")[0] for q in dsp_motion.knots.q])
    assert hip_x.min() == pytest.approx(-0.10, abs=5e-3) and hip_x.max() == pytest.approx(0.39, abs=5e-3)
    back_x = dsp_motion.poses[:, 0]
    assert back_x.min() == pytest.approx(-0.41, abs=5e-3) and back_x.max() == pytest.approx(0.47, abs=5e-3)


def test_at_on_and_off_the_grid(dsp_motion):
    """On the grid at(t) returns the stored row (read-only); off the grid the linear interpolation is
    within spacing^2/8 max|a| of the direct evaluation; the grid itself is within 1e-8 m of direct
    evaluation half-way between knots (cubic Hermite); outside [0, t_end] raises ParameterError."""
    hm = dsp_motion
    i = 12345
    s = hm.at(i * hm.spacing)
    assert s.poses is not None and np.shares_memory(s.poses, hm.poses)
    np.testing.assert_array_equal(s.q, hm.q[i])
    with pytest.raises(ValueError):
        s.q[0] = 1.0
    a_max = float(np.abs(hm.knots.accelerations).max())
    bound = hm.spacing**2 / 8 * a_max * 1.1
    rng = np.random.default_rng(7)
    worst_grid = worst_off = 0.0
    for k in rng.integers(0, hm.knots.t.size - 1, 12):
        t_mid = 0.5 * (hm.knots.t[k] + hm.knots.t[k + 1])  # on the grid, farthest from the knots
        exact = hm.evaluate_exact(t_mid)
        grid = hm.at(t_mid)
        worst_grid = max(worst_grid, float(np.abs(grid.poses - exact.poses).max()))
        np.testing.assert_allclose(grid.q, exact.q, atol=1e-8)
        np.testing.assert_allclose(grid.v, exact.v, atol=1e-8)
        np.testing.assert_allclose(grid.velocities, exact.velocities, atol=1e-8)
        t_off = t_mid + 0.37 * hm.spacing
        off, exact_off = hm.at(t_off), hm.evaluate_exact(t_off)
        worst_off = max(worst_off, float(np.abs(off.poses - exact_off.poses).max()))
    assert worst_grid < 1e-8, worst_grid
    assert worst_off < bound, (worst_off, bound)
    for bad in (-1e-3, hm.t_end + 1e-3, math.nan):
        with pytest.raises(exo_pin.ParameterError, match="outside the human motion's time range"):
            hm.at(bad)


def test_grid_is_public_and_read_only(lsp_motion):
    """What the compiled plant reads of the grid is public: ``inv_spacing`` = 1 / spacing [1/s]
    (read-only), ``poses`` and ``velocities`` (n_samples, 9) read-only arrays; t_end =
    (n_samples - 1) spacing, and both motions are GridMotions."""
    hm = lsp_motion
    assert isinstance(hm, H.GridMotion) and issubclass(H.WalkingMotion, H.GridMotion)
    assert hm.inv_spacing == 1.0 / hm.spacing
    with pytest.raises(AttributeError):
        hm.inv_spacing = 1.0
    assert hm.poses.shape == hm.velocities.shape == (hm.n_samples, 9)
    assert not hm.poses.flags.writeable and not hm.velocities.flags.writeable
    assert hm.t_end == (hm.n_samples - 1) * hm.spacing
    np.testing.assert_array_equal(hm.times, np.arange(hm.n_samples) * hm.spacing)


def test_human_package_exports_its_public_names():
    """exo_pin.human's __all__ is the union of its modules' __all__, each name importable."""
    from exo_pin.human import gait, motion, pattern, reference, walking

    modules = (reference, motion, gait, pattern, walking)
    assert set(H.__all__) == {name for m in modules for name in m.__all__}
    for m in modules:
        for name in m.__all__:
            assert getattr(H, name) is getattr(m, name), name


def test_motion_has_no_jumps(lsp_motion, dsp_motion):
    """Between neighbouring samples |dP| <= spacing max|P'| (1e-6 relative slack: the true maximum
    can fall between samples; 1e-13 absolute for round-off at a fixed cuff) and dP equals the trapezoid rule spacing (P'_i + P'_{i+1}) / 2 to 1e-11
    (poses and configurations)."""
    for hm in (lsp_motion, dsp_motion):
        h = hm.spacing
        for X, Xd in ((hm.poses, hm.velocities), (hm.q, hm.v)):
            dX = np.diff(X, axis=0)
            assert (np.abs(dX) <= h * np.abs(Xd).max(axis=0) * (1 + 1e-6) + 1e-13).all()
            trap = 0.5 * h * (Xd[1:] + Xd[:-1])
            assert np.abs(dX - trap).max() < 1e-11, np.abs(dX - trap).max()


def test_unreachable_stance_raises(exo):
    """Right sole 1.5 m ahead of the left cannot be reached: UnreachableStanceError with the time."""
    with pytest.raises(
        exo_pin.UnreachableStanceError, match=r"human motion \(DSP\) at t = 0 s: .*feet too far apart"
    ):
        H.HumanMotion.from_paper(exo, "DSP", duration=0.01, stance_targets={"r_sole": (1.5, 0.0, 0.0)})


def test_bad_motion_arguments(exo):
    """A reference of the wrong size, a missing heel target, an unknown contact: named errors."""
    with pytest.raises(exo_pin.ParameterError, match="phase DSP has 3 independent coordinates"):
        H.HumanMotion.from_joint_reference(exo, P.DSP, H.paper_reference("LSP"), duration=0.01)
    with pytest.raises(exo_pin.ParameterError, match="needs a pose \\(x, y, theta\\) for contact 'r_heel'"):
        H.HumanMotion.from_joint_reference(exo, P.RHS, H.paper_reference("LSP"), duration=0.01)
    with pytest.raises(exo_pin.UnknownNameError, match="unknown contact frame of phase LSP 'r_sole'"):
        H.HumanMotion.from_paper(exo, "LSP", duration=0.01, stance_targets={"r_sole": (0, 0, 0)})
    with pytest.raises(exo_pin.ParameterError, match="duration: expected a positive number"):
        H.HumanMotion.from_paper(exo, "LSP", duration=0.0)


def test_rsp_motion_stands_on_the_right_sole(exo):
    """RSP with the paper's six-joint sinusoids: the right sole stays at its target (1e-12) and the base
    velocity keeps it still (J v = 0 to 1e-12)."""
    hm = H.HumanMotion.from_joint_reference(
        exo, P.RSP, H.paper_reference("LSP"), duration=0.2, stance_targets={"r_sole": (0.3, 0.0, 0.1)}
    )
    for i in range(0, hm.n_samples, 101):
        np.testing.assert_allclose(exo.frame_pose(hm.q[i], "r_sole"), (0.3, 0.0, 0.1), atol=1e-12)
        np.testing.assert_allclose(exo.planar_jacobian(hm.q[i], "r_sole") @ hm.v[i], 0.0, atol=1e-12)


# ----------------------------------------------------------------------------- gait
@pytest.fixture(scope="module")
def gait():
    return H.GaitReference.from_csv()


def test_gait_series_is_periodic(gait):
    """theta, theta', theta'' at s = 0 and s = 1 agree to 1e-12 (and s = 0.5 differs)."""
    a0, a1, ah = gait.angles(0.0), gait.angles(1.0), gait.angles(0.5)
    for j in H.GAIT_JOINTS:
        np.testing.assert_allclose(np.array(a0[j]), np.array(a1[j]), atol=1e-12, err_msg=j)
        assert abs(a0[j].q - ah[j].q) > 1e-3
    np.testing.assert_allclose(gait.joint_angles(0.1), gait.joint_angles(0.1 + gait.stride_time), atol=1e-12)
    # the CSV's table value at s = 0: a0 + sum a_k (degrees)
    assert math.degrees(a0["knee"].q) == pytest.approx(21.79 - 7.45 - 12.95 + 0.12 - 0.93 - 0.24, abs=1e-12)


def test_gait_derivatives_against_finite_differences(gait, rng):
    """Time derivatives of the clinical angles and of our six joints equal central differences
    (h = 1e-6 s) to 1e-6 rad/s and 1e-4 rad/s^2."""
    t = rng.uniform(0.0, 2.0, 9)
    h = 1e-6
    s, sp, sm = t / gait.stride_time, (t + h) / gait.stride_time, (t - h) / gait.stride_time
    a, ap, am = gait.angles(s), gait.angles(sp), gait.angles(sm)
    for j in H.GAIT_JOINTS:
        np.testing.assert_allclose(a[j].qd, (ap[j].q - am[j].q) / (2 * h), atol=1e-6, err_msg=j)
        np.testing.assert_allclose(a[j].qdd, (ap[j].qd - am[j].qd) / (2 * h), atol=1e-4, err_msg=j)
    r, rp, rm = gait.joint_reference(t), gait.joint_reference(t + h), gait.joint_reference(t - h)
    assert r.q.shape == (9, 6)
    np.testing.assert_allclose(r.qd, (rp.q - rm.q) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(r.qdd, (rp.qd - rm.qd) / (2 * h), atol=1e-4)


def test_gait_legs_half_a_stride_apart(gait):
    """Right leg at stride fraction s, left at s + 1/2: q4 = hip(s), q3 = -hip(s + 1/2), q5 = -knee(s),
    q2 = knee(s + 1/2), q6 = ankle(s), q1 = -ankle(s + 1/2) (1e-14)."""
    t = 0.3
    s = t / gait.stride_time
    R, L = gait.angles(s), gait.angles(s + 0.5)
    q = gait.joint_angles(t)
    want = [-L["ankle"].q, L["knee"].q, -L["hip"].q, R["hip"].q, -R["knee"].q, R["ankle"].q]
    np.testing.assert_allclose(q, want, atol=1e-14)


def test_gait_mapping_on_the_model(exo):
    """With the trunk upright: hip flexion alpha puts the knee L sin(alpha) ahead of the hip (each leg);
    knee flexion beta puts the ankle L sin(beta) behind the knee; dorsiflexion lifts the toe above the
    heel; the pelvis stays upright; the feet's angles are hip - knee + ankle (all to 1e-12)."""
    q0 = exo.configuration(np.zeros(6))
    L_thigh = float(np.linalg.norm(_joint_position(exo, q0, "r_hip") - _joint_position(exo, q0, "r_knee")))
    L_shank = float(np.linalg.norm(_joint_position(exo, q0, "r_knee") - _joint_position(exo, q0, "r_ankle")))
    assert L_thigh == pytest.approx(0.43) and L_shank == pytest.approx(0.43)
    alpha, beta, delta = 0.4, 0.6, 0.2
    cases = {  # name: (left hip, knee, ankle), (right hip, knee, ankle)
        "hip": ((alpha, 0, 0), (alpha, 0, 0)),
        "knee": ((0, beta, 0), (0, beta, 0)),
        "ankle": ((0, 0, delta), (0, 0, delta)),
        "mixed": ((0.3, 0.5, -0.1), (-0.2, 0.1, 0.15)),
    }
    for name, (left, right) in cases.items():
        joints = H.joints_from_gait_angles(*left, *right)
        theta_l = float(H.foot_angle_from_gait_angles(*left))
        q = exo.configuration(joints, base=(0.0, 0.0, theta_l))
        pin.framesForwardKinematics(exo.model, exo.data, q)
        assert _planar_frame(exo, "back")[2] == pytest.approx(0.0, abs=1e-12), f"{name}: pelvis not upright"
        for side, (hip_a, knee_a, ankle_a) in (("l", left), ("r", right)):
            hip = _joint_position(exo, q, f"{side}_hip")
            knee = _joint_position(exo, q, f"{side}_knee")
            ankle = _joint_position(exo, q, f"{side}_ankle")
            assert knee[0] - hip[0] == pytest.approx(L_thigh * math.sin(hip_a), abs=1e-12), (name, side)
            assert ankle[0] - knee[0] == pytest.approx(L_shank * math.sin(hip_a - knee_a), abs=1e-12)
            pin.framesForwardKinematics(exo.model, exo.data, q)
            foot = _planar_frame(exo, f"{side}_sole")[2]
            assert foot == pytest.approx(hip_a - knee_a + ankle_a, abs=1e-12), (name, side)
            if name == "ankle":  # toes up by the heel-toe distance times sin(delta)
                toe, heel = _planar_frame(exo, f"{side}_toe"), _planar_frame(exo, f"{side}_heel")
                assert toe[1] - heel[1] == pytest.approx(0.27 * math.sin(delta), abs=1e-12), side
            if name == "knee":
                assert ankle[0] < knee[0]  # behind the knee line
    feet = H.GaitReference.from_csv().foot_angles(0.2)
    joints = H.GaitReference.from_csv().joint_angles(0.2)
    q = exo.configuration(joints, base=(0.0, 0.0, feet[0]))
    assert exo.frame_pose(q, "r_sole").theta == pytest.approx(feet[1], abs=1e-12)


def test_gait_knee_stays_flexed_and_within_seventy_degrees(gait):
    """Knee flexion over a stride lies in [-1, 70] deg and peaks above 55 deg in swing. The Fourier fit
    dips to -0.89 deg (slight hyperextension) at s = 0.975, just before heel strike: the lower bound is
    -1 deg, not 0, on purpose (it matters for closure: a straight knee is singular in double support)."""
    knee = np.degrees(gait.angles(np.linspace(0.0, 1.0, 20001))["knee"].q)
    assert -1.0 <= knee.min() < 0.0 and 55.0 < knee.max() <= 70.0, (knee.min(), knee.max())
    hip = np.degrees(gait.angles(np.linspace(0.0, 1.0, 2001))["hip"].q)
    assert -20.0 < hip.min() < -10.0 and 20.0 < hip.max() < 30.0  # Winter: about -17 to +25 deg


def test_gait_csv_errors(tmp_path):
    """A missing file raises FileMissingError; a bad header or a missing joint raises ParameterError."""
    with pytest.raises(exo_pin.FileMissingError, match="gait Fourier table not found"):
        H.GaitReference.from_csv(tmp_path / "nope.csv")
    bad = tmp_path / "bad.csv"
    bad.write_text("# comment\njoint,a0,a1\nhip,1,2\n")
    with pytest.raises(exo_pin.ParameterError, match="header"):
        H.GaitReference.from_csv(bad)
    short = tmp_path / "short.csv"
    short.write_text("joint,a0,a1,b1\nhip,1,2,3\nknee,1,2,3\n")
    with pytest.raises(exo_pin.ParameterError, match=r"no rows for \['ankle'\]"):
        H.GaitReference.from_csv(short)
    ok = tmp_path / "ok.csv"
    ok.write_text("joint,a0,a1,b1\nhip,10,0,0\nknee,20,0,0\nankle,5,0,0\n")
    g = H.GaitReference.from_csv(ok, stride_time=1.2)
    assert g.harmonics == 1 and math.degrees(g.angles(0.3)["knee"].q) == pytest.approx(20.0)
