"""Good citizenship: importing exo_pin changes no process-wide state (BLAS threads are limited
only inside the hot loops), ``RigidBodyModel.floating`` refuses a model that is not floating,
and the public model classes have short, informative reprs."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

import exo_pin
from exo_pin.model import RigidBodyModel

_PROBE = r"""
import json, sys
import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

def blas():
    return sorted({d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"})

threadpool_limits(limits=2, user_api="blas")   # a user's notebook setting
out = {"before": blas()}
import exo_pin
out["after_import"] = blas()
with exo_pin.limited_blas_threads():
    out["inside"] = blas()
out["after_block"] = blas()
from exo_pin import sim
seen = []
real = sim.Plant.interaction  # called inside simulate on both paths (the compiled loop
def spy(self, *a, **k):      # calls no Plant.advance)
    if not seen:
        seen.append(blas())
    return real(self, *a, **k)
sim.Plant.interaction = spy
from exo_pin import human, phases
from exo_pin.control import build_controller
exo = exo_pin.ExoModel.from_urdf()
hyd = exo_pin.hydraulics.HydraulicParameters.from_toml()
motion = human.HumanMotion.from_paper(exo, "LSP", duration=0.02)
plant = sim.Plant(exo, hyd, phases.LSP)
x0 = sim.static_initial_state(plant, motion.at(0.0).q)
ctrl = build_controller("C2", human=motion, reference=human.paper_reference("LSP"))
sim.simulate(plant, ctrl, x0, sim.SimulationOptions(duration=0.002))
out["inside_simulate"] = seen[0]
out["after_simulate"] = blas()
print(json.dumps(out))
"""


def test_import_leaves_blas_threads_alone_and_the_hot_loop_limits_them():
    """A process that set 2 BLAS threads keeps 2 after ``import exo_pin``; simulate() runs
    its loop at 1 and restores 2; ``limited_blas_threads`` does the same for a user's block."""
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    if not out["before"]:
        pytest.skip("threadpoolctl sees no BLAS library in this process")
    assert out["before"] == [2], out
    assert out["after_import"] == [2], f"import exo_pin changed the BLAS threads: {out}"
    assert out["inside"] == [1] and out["inside_simulate"] == [1], out
    assert out["after_block"] == [2] and out["after_simulate"] == [2], out


def test_floating_refuses_a_fixed_base_model():
    """A fixed-base manipulator (first joint revolute) would give B_a of shape (6, 0):
    ModelError naming the joint type and how to load it floating."""
    arm = pin.buildSampleModelManipulator()
    with pytest.raises(exo_pin.ModelError, match=r"free-flyer.*JointModelRX"):
        RigidBodyModel.floating(arm)
    with pytest.raises(exo_pin.ModelError, match=r"pinocchio\.Model"):
        RigidBodyModel.floating("talos.urdf")
    bare = pin.Model()
    bare.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "root")
    with pytest.raises(exo_pin.ModelError, match="no actuated joint"):
        RigidBodyModel.floating(bare)
    humanoid = RigidBodyModel.floating(pin.buildSampleModelHumanoid())
    assert humanoid.B_a.shape == (humanoid.model.nv, humanoid.model.nv - 6)
    np.testing.assert_array_equal(humanoid.B_a[6:], np.eye(humanoid.model.nv - 6))


def test_reprs_are_short_and_say_what_the_object_is(exo):
    humanoid = RigidBodyModel.floating(pin.buildSampleModelHumanoid())
    text = repr(humanoid)
    assert text.startswith("RigidBodyModel(") and "nv=34" in text and "nu=28" in text
    assert repr(exo).startswith("ExoModel('exo_sagittal.urdf', nq=9") and "32.0 kg" in repr(exo)
    terms = exo.terms(np.zeros(9), np.zeros(9))
    assert repr(terms).startswith("DynamicsTerms(M (9, 9), C (9, 9), G (9,)") and "l_sole" in repr(terms)
    assert repr(terms.jacobians) == (
        "FrameArrays(['l_sole', 'r_sole', 'l_heel', 'r_heel', 'l_toe', 'r_toe', 'back', 'l_cuff', "
        "'r_cuff'], shape=(9, 3, 9))"
    )
    for obj in (humanoid, exo, terms, terms.jacobians):
        assert len(repr(obj)) < 200 and "\n" not in repr(obj)
