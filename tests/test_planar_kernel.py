"""The compiled planar rigid-body kernel (exo_pin._kernels.planar) against Pinocchio.

Every quantity the fast paths take from the kernel instead of Pinocchio, at random states and
for every frame of the model: crba, nonLinearEffects, computeGeneralizedGravity,
computeCoriolisMatrix, rnea, the frame placements oMf, the planar rows (0, 1, 5) of the
LOCAL_WORLD_ALIGNED frame Jacobian and of its time variation, and the classical frame
acceleration at zero joint acceleration. Errors are measured relative to the scale of the
quantity over all frames (a frame at rest has a zero drift that Pinocchio gives as ~1e-16).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import exo_pin
from exo_pin._kernels import planar as kp
from exo_pin.model import planar_tree

TOL = 1e-12
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
ROWS = [0, 1, 5]


def _states(rng, n=25):
    for _ in range(n):
        q = np.concatenate((rng.uniform(-2.0, 2.0, 3), rng.uniform(-1.5, 1.5, 6)))
        v = rng.normal(scale=2.0, size=9)
        yield q, v


def _check(name, got, want, scale=None):
    scale = max(float(np.abs(want).max()) if scale is None else scale, 1.0)
    err = float(np.abs(np.asarray(got) - np.asarray(want)).max()) / scale
    assert err <= TOL, f"{name}: planar kernel vs Pinocchio, error {err:.2e} relative to scale {scale:.3g}"


@pytest.fixture(scope="module")
def payload_exo(exo):
    """A model with an off-axis point mass (Set 3) and a different gravity: the tree must follow."""
    out = exo.with_added_mass("r_shank", 2.72, (0.03, -0.2, 0.05))
    out.model.gravity = pin.Motion(np.array([0.4, -9.7, 0.0, 0.0, 0.0, 0.0]))
    return out


@pytest.mark.parametrize("which", ["nominal", "payload"])
def test_dynamics_match_pinocchio(exo, payload_exo, rng, which):
    """M (crba), nle, G, C (Christoffel, computeCoriolisMatrix) and rnea at random states."""
    robot = exo if which == "nominal" else payload_exo
    model = robot.model
    data = model.createData()
    T = planar_tree(model)
    assert T is not None, "the exoskeleton must be recognised as planar"
    M, C = np.empty((9, 9)), np.empty((9, 9))
    nle, G = np.empty(9), np.empty(9)
    work = np.empty((model.njoints, 6))
    for q, v in _states(rng):
        kp.forward(T.JT, T.JI, q, v, T.KS)
        kp.mass_matrix(T.JT, T.JI, T.KS, M, work)
        kp.bias_terms(T.JT, T.JI, T.KS, nle, G, work)
        kp.coriolis_matrix(T.JT, T.JI, T.KS, C)
        M_ref = pin.crba(model, data, q)
        M_ref = np.triu(M_ref) + np.triu(M_ref, 1).T
        _check("M", M, M_ref)
        _check("nle", nle, pin.nonLinearEffects(model, data, q, v))
        _check("G", G, pin.computeGeneralizedGravity(model, data, q))
        _check("C", C, pin.computeCoriolisMatrix(model, data, q, v))
        a = rng.normal(size=9)
        _check("rnea", M @ a + nle, pin.rnea(model, data, q, v, a))
        # the properties themselves: C v + G = nle; M' = C + C^T (by a central difference)
        _check("C v + G", C @ v + G, nle)
        eps = 1e-6
        Mp, Mm = np.empty((9, 9)), np.empty((9, 9))
        kp.forward(T.JT, T.JI, q + eps * v, v, T.KS)
        kp.mass_matrix(T.JT, T.JI, T.KS, Mp, work)
        kp.forward(T.JT, T.JI, q - eps * v, v, T.KS)
        kp.mass_matrix(T.JT, T.JI, T.KS, Mm, work)
        Mdot = (Mp - Mm) / (2 * eps)
        err = float(np.abs(Mdot - C - C.T).max())
        assert err <= 1e-7 * max(1.0, float(np.abs(Mdot).max())), f"M' != C + C^T: error {err:.2e}"


def test_frames_match_pinocchio(exo, rng):
    """Every frame: pose (oMf), planar LWA Jacobian, its time variation, classical drift."""
    model = exo.model
    data = model.createData()
    T = exo.planar_tree
    nf = len(model.frames)
    pose, drift = np.empty(5), np.empty(3)
    J, Jd = np.empty((3, 9)), np.empty((3, 9))
    for q, v in _states(rng, 20):
        kp.forward(T.JT, T.JI, q, v, T.KS)
        pin.forwardKinematics(model, data, q, v, np.zeros(9))
        pin.updateFramePlacements(model, data)
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        got = {"pose": [], "J": [], "Jd": [], "drift": []}
        want = {"pose": [], "J": [], "Jd": [], "drift": []}
        for f in range(nf):
            kp.frame_pose(T.FT, T.FP, T.KS, f, pose)
            oMf = data.oMf[f]
            got["pose"].append(pose.copy())
            want["pose"].append(np.concatenate((oMf.translation, oMf.rotation[:2, 0])))
            assert (
                abs(np.arctan2(pose[4], pose[3]) - np.arctan2(oMf.rotation[1, 0], oMf.rotation[0, 0])) < 1e-12
            )
            kp.frame_jacobian(T.JI, T.FT, T.FP, T.KS, f, J)
            got["J"].append(J.copy())
            want["J"].append(pin.getFrameJacobian(model, data, f, LWA)[ROWS])
            kp.frame_jacobian_dot(T.JI, T.FT, T.FP, T.KS, f, Jd)
            got["Jd"].append(Jd.copy())
            want["Jd"].append(pin.getFrameJacobianTimeVariation(model, data, f, LWA)[ROWS])
            kp.frame_drift(T.FT, T.FP, T.KS, f, drift)
            a = pin.getFrameClassicalAcceleration(model, data, f, LWA)
            got["drift"].append(drift.copy())
            want["drift"].append(np.array([a.linear[0], a.linear[1], a.angular[2]]))
        for key in got:
            g, w = np.array(got[key]), np.array(want[key])
            for f in range(nf):
                _check(f"{key} of frame {model.frames[f].name}", g[f], w[f], scale=float(np.abs(w).max()))
        # the drift is J' v (the LWA time variation times v)
        _check("drift = J' v", np.array(got["drift"]), np.array(got["Jd"]) @ v)


def test_non_planar_models_are_refused():
    """A joint about another axis, or gravity out of the plane: no tree (the Pinocchio path runs)."""
    model = pin.Model()
    model.addJoint(0, pin.JointModelRX(), pin.SE3.Identity(), "rx")
    assert planar_tree(model) is None
    model = pin.Model()
    model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "rz")
    model.gravity = pin.Motion(np.array([0.0, 0.0, -9.81, 0.0, 0.0, 0.0]))
    assert planar_tree(model) is None
    tilted = pin.SE3(pin.utils.rotate("x", 0.1), np.zeros(3))
    model = pin.Model()
    model.addJoint(0, pin.JointModelRZ(), tilted, "rz")
    model.gravity = pin.Motion(np.array([0.0, -9.81, 0.0, 0.0, 0.0, 0.0]))
    assert planar_tree(model) is None
    assert exo_pin.ExoModel.from_urdf().planar_tree is not None
