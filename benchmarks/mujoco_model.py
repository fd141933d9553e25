"""A MuJoCo model of the same exoskeleton, as an anchor for the plant's step cost.

The MJCF is generated from the Pinocchio model of an :class:`exo_pin.ExoModel` (not from the
URDF text), so it has the same chain, joint placements, masses, centres of mass and
rotational inertias, including anything added to the Pinocchio model (e.g. a payload):

- one MuJoCo body per moving Pinocchio joint; the massless root joints PX, PY (identity
  placements) are merged into the body of the next joint, so the root body ``l_foot``
  carries three joints ``root_x`` (slide x), ``root_y`` (slide y), ``root_rz`` (hinge z),
  and the six chain joints are hinges about z. MuJoCo's ``qpos``/``qvel`` then hold the
  same nine coordinates as ``q = [x_l, y_l, theta_l, q1..q6]``, in the same order
  (:func:`pinocchio_to_mujoco_dofs` checks it by name);
- gravity ``model.gravity`` of the Pinocchio model (0, -9.81, 0) [m/s^2];
- both soles welded to the ground (``<equality><weld>``) at a given stance configuration
  (the DSP stance of the benchmark), RK4 integrator, timestep 1e-4 s by default;
- no geoms (nothing collides, no contact detection), no joint limits, no damping or
  armature: the rigid-body dynamics with the two welds, and nothing else. The hydraulics,
  the interface and the controller are not in it; it is a yardstick for what one RK4 step
  of the constrained multibody costs in a mature C engine.

MuJoCo's welds are soft constraints (``solref``/``solimp``); ours are exact (KKT). That
changes the motion, not the cost of a step, which is what the benchmark measures.
``mujoco`` is optional: ``pip install -e .[bench]``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import NamedTuple
from xml.sax.saxutils import quoteattr

import numpy as np
import pinocchio as pin

#: Frames that get a MuJoCo site (the welded soles and the interaction points).
SITE_FRAMES: tuple[str, ...] = ("l_sole", "r_sole", "back", "l_cuff", "r_cuff")
#: The frames welded to the ground in the benchmark's stance (double support).
WELD_FRAMES: tuple[str, ...] = ("l_sole", "r_sole")

_SLIDE = {"JointModelPX": (1.0, 0.0, 0.0), "JointModelPY": (0.0, 1.0, 0.0), "JointModelPZ": (0.0, 0.0, 1.0)}
_HINGE = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}


def mujoco_available() -> bool:
    """Whether the optional ``mujoco`` package imports."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return False
    return True


def _vec(x) -> str:
    return " ".join(repr(float(v)) for v in np.asarray(x, dtype=float).ravel())


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    x, y, z, w = pin.Quaternion(np.asarray(R, dtype=float)).coeffs()
    return np.array([w, x, y, z])


def _joint_xml(model: pin.Model, jid: int) -> str:
    joint = model.joints[jid]
    kind = joint.shortname()
    name = quoteattr(model.names[jid])
    if kind in _SLIDE:
        return f'<joint name={name} type="slide" axis="{_vec(_SLIDE[kind])}"/>'
    if kind in _HINGE:
        return f'<joint name={name} type="hinge" axis="{_vec(_HINGE[kind])}"/>'
    if kind == "JointModelRevoluteUnaligned":
        return f'<joint name={name} type="hinge" axis="{_vec(joint.extract().axis)}"/>'
    if kind == "JointModelPrismaticUnaligned":
        return f'<joint name={name} type="slide" axis="{_vec(joint.extract().axis)}"/>'
    raise ValueError(
        f"joint {model.names[jid]!r}: type {kind} has no MuJoCo counterpart here (1-DoF joints only)"
    )


def _inertial_xml(inertia: pin.Inertia) -> str:
    I = np.asarray(inertia.inertia)  # about the COM, in the body frame [kg m^2]
    full = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
    return (
        f'<inertial pos="{_vec(inertia.lever)}" mass="{float(inertia.mass)!r}" fullinertia="{_vec(full)}"/>'
    )


def mjcf_from_pinocchio(
    model: pin.Model,
    stance_q: np.ndarray,
    *,
    timestep: float = 1e-4,
    integrator: str = "RK4",
    weld_frames: Sequence[str] = WELD_FRAMES,
    site_frames: Sequence[str] = SITE_FRAMES,
) -> str:
    """MJCF text of a Pinocchio model of 1-DoF joints, with ``weld_frames`` welded to the world.

    Args:
        model: the Pinocchio model (e.g. ``ExoModel.model``); its gravity is used.
        stance_q: the configuration at which the weld frames are fixed, shape (nq,) [m, rad].
        timestep: MuJoCo step [s]. integrator: ``"RK4"``, ``"Euler"``, ``"implicitfast"``...
        weld_frames: frames welded to the ground at their ``stance_q`` pose.
        site_frames: frames that get a site of the same name (plus every weld frame).
    Raises:
        ValueError: a joint that is not 1-DoF, or a merged root joint that is not massless.
    """
    stance_q = np.asarray(stance_q, dtype=float)
    if stance_q.shape != (model.nq,):
        raise ValueError(f"stance_q: expected shape ({model.nq},), got {stance_q.shape}")
    if model.nq != model.nv:
        raise ValueError(f"expected nq == nv (1-DoF joints), got nq={model.nq}, nv={model.nv}")
    children: dict[int, list[int]] = {j: [] for j in range(model.njoints)}
    for j in range(1, model.njoints):
        children[model.parents[j]].append(j)

    # A massless joint with one child placed at its own origin shares the child's body.
    def merged_into_child(j: int) -> bool:
        kids = children[j]
        return (
            j > 0
            and model.inertias[j].mass == 0.0
            and len(kids) == 1
            and model.jointPlacements[kids[0]].isIdentity()
        )

    frames_by_joint: dict[int, list[pin.Frame]] = {}
    wanted = list(dict.fromkeys([*site_frames, *weld_frames]))
    for name in wanted:
        if not model.existFrame(name):
            raise ValueError(f"frame {name!r} is not in the model")
        f = model.frames[model.getFrameId(name)]
        frames_by_joint.setdefault(f.parentJoint, []).append(f)

    body_name: dict[int, str] = {}
    for f in model.frames:  # the link carried by each joint names its body
        if f.type == pin.FrameType.BODY and f.parentJoint not in body_name:
            body_name[f.parentJoint] = f.name

    def body_xml(j: int, pending: list[int], indent: str) -> list[str]:
        if merged_into_child(j):
            return body_xml(children[j][0], [*pending, j], indent)
        first = pending[0] if pending else j
        M = model.jointPlacements[first]
        lines = [
            f'{indent}<body name={quoteattr(body_name.get(j, model.names[j]))} pos="{_vec(M.translation)}" '
            f'quat="{_vec(_quat_wxyz(M.rotation))}">'
        ]
        inner = indent + "  "
        lines += [inner + _joint_xml(model, k) for k in [*pending, j]]
        if model.inertias[j].mass > 0:
            lines.append(inner + _inertial_xml(model.inertias[j]))
        for f in frames_by_joint.get(j, []):
            lines.append(
                f'{inner}<site name={quoteattr(f.name)} pos="{_vec(f.placement.translation)}" '
                f'quat="{_vec(_quat_wxyz(f.placement.rotation))}"/>'
            )
        for c in children[j]:
            lines += body_xml(c, [], inner)
        lines.append(f"{indent}</body>")
        return lines

    data = model.createData()
    pin.framesForwardKinematics(model, data, stance_q)
    welds = []
    for name in weld_frames:
        f_id = model.getFrameId(name)
        f = model.frames[f_id]
        j = f.parentJoint
        # MuJoCo's weld residual (engine): position  (x1 + R1 relpos) - (x2 + R2 anchor),
        # orientation  from q1 relquat against q2. Body2 is the world, so the weld point is
        # the sole frame: relpos its position in body1 (the joint's frame), anchor its
        # stance position in the world, relquat body1's orientation relative to the world's
        # at the stance, inverted (the world's relative to body1).
        oMb = data.oMi[j]
        relquat = _quat_wxyz(oMb.rotation.T)
        welds.append(
            f"    <weld name={quoteattr('weld_' + name)} body1={quoteattr(body_name.get(j, model.names[j]))} "
            f'relpose="{_vec(f.placement.translation)} {_vec(relquat)}" '
            f'anchor="{_vec(data.oMf[f_id].translation)}"/>'
        )
    g = np.asarray(model.gravity.linear)
    lines = [
        f"<mujoco model={quoteattr(model.name or 'exo')}>",
        '  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>',
        f'  <option timestep="{float(timestep)!r}" integrator="{integrator}" gravity="{_vec(g)}"/>',
        "  <worldbody>",
    ]
    for c in children[0]:
        lines += body_xml(c, [], "    ")
    lines += ["  </worldbody>", "  <equality>", *welds, "  </equality>", "</mujoco>"]
    return "\n".join(lines) + "\n"


class MujocoExo(NamedTuple):
    """A compiled MuJoCo twin of a Pinocchio model.

    Attributes:
        model, data: ``mujoco.MjModel`` and ``mujoco.MjData``.
        dofs: MuJoCo dof index of each Pinocchio velocity index, shape (nv,), so that
            ``v_mj[dofs] = v_pin`` (and the same for qpos, 1-DoF joints only).
        stance_q: the welded stance, shape (nq,) [m, rad].
        xml: the MJCF text.
    """

    model: object
    data: object
    dofs: np.ndarray
    stance_q: np.ndarray
    xml: str

    def set_state(self, q: np.ndarray, v: np.ndarray | None = None) -> None:
        """Set MuJoCo's qpos/qvel from Pinocchio's q, v [m, rad, m/s, rad/s]; zero controls."""
        d = self.data
        d.qpos[self.dofs] = q
        d.qvel[:] = 0.0
        if v is not None:
            d.qvel[self.dofs] = v
        d.qacc_warmstart[:] = 0.0
        d.time = 0.0

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """MuJoCo's joint-space inertia matrix at q in Pinocchio's order, shape (nv, nv) [kg, kg m, kg m^2]."""
        import mujoco

        self.set_state(q)
        mujoco.mj_forward(self.model, self.data)
        nv = self.model.nv
        M, e, col = np.zeros((nv, nv)), np.zeros(nv), np.zeros(nv)
        for i in range(nv):  # M e_i column by column: mj_mulM's signature is stable across 3.x
            e[:] = 0.0
            e[i] = 1.0
            mujoco.mj_mulM(self.model, self.data, col, e)
            M[:, i] = col
        return M[np.ix_(self.dofs, self.dofs)]

    def bias(self, q: np.ndarray, v: np.ndarray | None = None) -> np.ndarray:
        """MuJoCo's bias forces ``qfrc_bias`` (gravity + Coriolis/centrifugal) in Pinocchio's
        order, shape (nv,) [N, N m]; at v = 0 the generalized gravity G(q)."""
        import mujoco

        self.set_state(q, v)
        mujoco.mj_forward(self.model, self.data)
        return np.array(self.data.qfrc_bias)[self.dofs]


def pinocchio_to_mujoco_dofs(model: pin.Model, mj_model) -> np.ndarray:
    """MuJoCo dof index of each Pinocchio velocity index, matched by joint name, shape (nv,)."""
    import mujoco

    dofs = np.empty(model.nv, dtype=int)
    for j in range(1, model.njoints):
        jid = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, model.names[j])
        if jid < 0:
            raise ValueError(f"joint {model.names[j]!r} is missing from the MuJoCo model")
        dofs[model.idx_vs[j]] = mj_model.jnt_dofadr[jid]
    return dofs


def build_mujoco_exo(model: pin.Model, stance_q: np.ndarray, **mjcf_options) -> MujocoExo:
    """Compile :func:`mjcf_from_pinocchio` and put the data at the stance, at rest.

    Raises:
        ImportError: ``mujoco`` is not installed (``pip install -e .[bench]``).
    """
    import mujoco

    xml = mjcf_from_pinocchio(model, stance_q, **mjcf_options)
    mj_model = mujoco.MjModel.from_xml_string(xml)
    exo = MujocoExo(
        mj_model, mujoco.MjData(mj_model), pinocchio_to_mujoco_dofs(model, mj_model), np.array(stance_q), xml
    )
    exo.set_state(exo.stance_q)
    return exo


def rk4_step_batch(exo: MujocoExo, steps: int, cpu: list | None = None) -> float:
    """Wall time [µs] per ``mujoco.mj_step`` over ``steps`` steps from the stance at rest
    (``cpu`` given: the process's CPU time per step [µs] is appended to it).

    The state is reset to the stance before the batch (untimed) and ``qfrc_applied`` holds
    the generalized gravity there, so the exoskeleton stands still in its welds, as a
    controlled exoskeleton would, and every batch starts alike.
    """
    import mujoco

    m, d = exo.model, exo.data
    exo.set_state(exo.stance_q)
    d.qfrc_applied[:] = 0.0
    mujoco.mj_forward(m, d)
    d.qfrc_applied[:] = d.qfrc_bias
    step = mujoco.mj_step
    c0 = time.process_time()
    t0 = time.perf_counter()
    for _ in range(steps):
        step(m, d)
    wall = (time.perf_counter() - t0) / steps * 1e6
    if cpu is not None:
        cpu.append((time.process_time() - c0) / steps * 1e6)
    return wall


def stance_from_scenario(exo, scenario_path) -> np.ndarray:
    """The initial configuration of a scenario's human motion (both soles on the ground in
    DSP), shape (9,) [m, rad]."""
    from exo_pin.scenarios import build_human_motion, load_scenario

    scenario = load_scenario(scenario_path).with_times(0.01)
    return np.array(build_human_motion(scenario, exo).at(0.0).q)
