"""Trace C2's virtual torque (Eq. 39) term by term, and the contact-aware allocation's rows, per
control sample over a time window of a walk: docs/walk.md, "What still limits the walk".

    PYTHONPATH=. python scripts/walk_trace.py --window 2.150:2.165 --steps 20 --cadence 100 \\
        --step-length 0.6 --payload 20 --wearer-mass 75 --initiation-steps 2 \\
        --first-step-fraction 0.5 --initiation-shift 0.15 --pendulum-height 0.9

Every option of ``exo-pin walk`` is taken as it is (``exo_pin.cli_walk``); the walk runs with C2
on its numpy reference backend (the same arithmetic as the compiled one; the tests hold them to
1e-9). Inside ``--window T0:T1`` [s] each control sample records:

- the phase, with the points it unloads in brackets (``DSP[l_heel]``, ``LTO[l_toe]``: the heel
  off and the toe's unloading), and its independent coordinates (indices into q, up to 6; q is
  root_x, root_y, root_rz, l_ankle, l_knee, l_hip, r_hip, r_knee, r_ankle: the chain from the
  left foot, and the load forces P_Ld follow its six joints);
- Eq. 39's terms on them [N m]: ``inertia`` M q''_r, ``coriolis`` C q'_r, ``gravity`` G,
  ``friction`` B q'_r, ``interaction`` J_hm^T F_hm (with the wearer's plate loads, as C2 counts
  them), ``feedback`` K3 z3, and their sum ``tau_d`` (minus the adapted Delta3);
- ``tau_previous``: what the previous sample's load forces give on this sample's coordinates,
  B_r h P_Ld(previous) [N m]: at a phase switch, tau_d - tau_previous is the step the switch
  asks of the cylinders;
- the desired and reference accelerations q''_d, q''_r [rad/s^2] on those coordinates;
- the allocated load forces P_Ld (6,) [N] and C2's own |tau_d| [N m] (``tau_d_norm``: the
  terms above must add up to it);
- the contact-aware allocation's rows at that P_Ld: a label each (``r_sole heel share >= 5``,
  ``l_toe normal >= 30``, ``l_sole heel share <= unloading ramp``, ...) and its slack [N] (>= 0
  when the row holds, 0 when it binds), and for a lower-bound row the predicted force itself.

Writes the trace to ``--trace FILE`` (.npz, NaN-padded arrays) and prints, for every phase
switch inside the window, the sample before it and ``--after`` samples after it.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
from pathlib import Path

import numpy as np

from exo_pin import constrained
from exo_pin.cli_walk import add_walk_arguments, walk_parameters
from exo_pin.control import arc as _arc
from exo_pin.control import contact_allocation as _ca
from exo_pin.hydraulics import lumped_terms, reduced_friction_matrix
from exo_pin.model import ExoModel

TERMS = (
    "inertia",
    "coriolis",
    "gravity",
    "friction",
    "interaction",
    "feedback",
    "tau_d",
    "a_desired",
    "a_reference",
    "tau_previous",
)
MAX_ROWS = 16


def row_labels(allocator, count: int) -> list[str]:
    """Labels of ``ContactAwareAllocator.contact_rows``'s normal rows, in its order."""
    s, names = allocator.settings, allocator.exo.model.frames
    margin = allocator._share_margin  # point_margin, or double_support_margin in double support
    labels = []
    for start, _ in allocator._flat:
        unload = allocator._unload_share.get(start)
        if margin is None and unload is None:
            continue
        frame = names[allocator._sole_ids[start]].name
        for share in ("toe", "heel"):
            if share == unload:
                labels.append(f"{frame} {share} share <= unloading ramp")
            elif margin is not None:
                labels.append(f"{frame} {share} share >= {margin:g}")
    for start, fid in allocator._rows:
        frame = names[fid].name
        if start in allocator._unload_point:
            labels.append(f"{frame} normal <= unloading ramp")
            if math.isfinite(s.unload_tangential):
                labels += [f"{frame} tangential <= ramp", f"{frame} -tangential <= ramp"]
            continue
        labels.append(f"{frame} normal >= {s.normal_margin:g}")
    if len(labels) != count:  # a phase's first sample: the tangential ramps start at the next one
        labels = [lab for lab in labels if "tangential" not in lab]
    return labels if len(labels) == count else [f"row {k}" for k in range(count)]


class Tracer:
    """Records C2's Eq. 39 terms and the allocation's rows for samples with t0 <= t <= t1."""

    def __init__(self, t0: float, t1: float):
        self.t0, self.t1 = t0, t1
        self.samples: list[dict] = []
        self._t = math.nan

    def _inside(self) -> bool:
        return self.t0 <= self._t <= self.t1

    @contextlib.contextmanager
    def installed(self):
        """C2 on its reference backend with the recording wrappers, restored on exit."""
        low, alloc = _arc.AdaptiveRobustLowLevel, _ca.ContactAwareAllocator
        saved = (low.__init__, low.command, low._command_reference, alloc.contact_rows, alloc.__call__)
        init, command, reference, rows, call = saved
        tracer = self

        def traced_init(self, gains=None, *, backend="compiled"):
            init(self, gains, backend="reference")

        def traced_command(self, t, m, desired):
            tracer._t = float(t)
            return command(self, t, m, desired)

        def traced_reference(self, m, desired):
            if not tracer._inside():
                return reference(self, m, desired)
            # C2's state before the sample: its velocity estimate (the reduced model is taken
            # at it), the previous load forces and the adapted Delta3
            v_hat = self._v_hat.copy()
            P_prev = None if self._P_Ld_last is None else self._P_Ld_last.copy()
            delta3 = self.delta3.value.copy()
            u = reference(self, m, desired)
            sample = tracer._terms(self, m, desired, v_hat, P_prev, delta3)
            sample["P_Ld"] = np.array(self._P_Ld_last, dtype=float)
            sample["tau_d_norm"] = float(self._signals["tau_virtual_norm"])
            tracer.samples.append(sample)
            return u

        def traced_rows(self, *args, **kwargs):
            normal, friction = rows(self, *args, **kwargs)
            self._traced_rows = normal
            return normal, friction

        def traced_call(self, *args, **kwargs):
            P = call(self, *args, **kwargs)
            if tracer._inside() and tracer.samples and getattr(self, "_traced_rows", None) is not None:
                tracer.samples[-1]["rows"] = tracer._rows(self, self._traced_rows, P)
            return P

        low.__init__, low.command, low._command_reference = traced_init, traced_command, traced_reference
        alloc.contact_rows, alloc.__call__ = traced_rows, traced_call
        try:
            yield self
        finally:
            low.__init__, low.command, low._command_reference, alloc.contact_rows, alloc.__call__ = saved

    def _terms(self, c2, m, desired, v_hat, P_prev, delta3) -> dict:
        """Eq. 39's terms of the sample C2 just computed (``arc.virtual_torque_terms``, its own
        arithmetic), from its state before the sample (v_hat, P_prev, delta3) and the velocity it
        used: the measured one, or its observer's after this sample's update."""
        p, ind = c2.params, c2.ind
        q = m.q
        red = constrained.reduced_model_reference(c2.exo, c2.phase, q, v_hat)
        h = lumped_terms(p, q[3:], m.P1, m.P2, np.ones(6)).h
        friction = reduced_friction_matrix(p, h, red.S)
        v_ind = c2.w.copy() if m.v is None else m.v[ind]
        t = _arc.virtual_torque_terms(red, friction, red.J_hm.T @ m.F_hm, c2.g, q[ind], v_ind, desired, ind)
        return {
            "t": self._t,
            "phase": c2.phase.name + (f"[{','.join(c2.phase.unloading)}]" if c2.phase.unloading else ""),
            "independent": np.asarray(ind),
            "inertia": t.inertia,
            "coriolis": t.coriolis,
            "gravity": np.array(t.gravity, dtype=float),
            "friction": t.friction,
            "interaction": t.interaction,
            "feedback": t.feedback,
            "tau_d": t.inertia + t.coriolis + t.gravity + t.friction - delta3 - t.interaction - t.feedback,
            "a_desired": np.array(desired.a[ind], dtype=float),
            "a_reference": t.a_reference,
            "tau_previous": red.B @ (h * P_prev) if P_prev is not None else np.full(len(ind), np.nan),
        }

    @staticmethod
    def _rows(allocator, normal, P) -> dict:
        labels = row_labels(allocator, len(normal))
        slack, value = [], []
        for row, lower, upper, margin in normal:
            x = float(np.dot(row, P))
            slack.append(min(x - lower, upper - x))
            value.append(
                margin - lower + x if math.isfinite(lower) and not math.isfinite(upper) else math.nan
            )
        return {"labels": labels, "slack": np.array(slack), "value": np.array(value)}

    def arrays(self) -> dict[str, np.ndarray]:
        """The trace as NaN-padded arrays (n samples; up to 6 coordinates, MAX_ROWS rows)."""
        n = len(self.samples)
        out = {
            "t": np.array([s["t"] for s in self.samples]),
            "phase": np.array([s["phase"] for s in self.samples]),
            "independent": np.full((n, 6), -1, dtype=np.int64),
            "P_Ld": np.full((n, 6), np.nan),
            "tau_d_norm": np.array([s.get("tau_d_norm", np.nan) for s in self.samples]),
            "row_slack": np.full((n, MAX_ROWS), np.nan),
            "row_value": np.full((n, MAX_ROWS), np.nan),
            "row_label": np.full((n, MAX_ROWS), "", dtype=object),
        }
        for name in TERMS:
            out[name] = np.full((n, 6), np.nan)
        for i, s in enumerate(self.samples):
            k = len(s["independent"])
            out["independent"][i, :k] = s["independent"]
            for name in TERMS:
                out[name][i, :k] = s[name]
            if "P_Ld" in s:
                out["P_Ld"][i] = s["P_Ld"]
            if "rows" in s:
                r = s["rows"]
                j = min(len(r["labels"]), MAX_ROWS)
                out["row_slack"][i, :j] = r["slack"][:j]
                out["row_value"][i, :j] = r["value"][:j]
                out["row_label"][i, :j] = r["labels"][:j]
        out["row_label"] = out["row_label"].astype(str)
        return out


def _print_switches(trace: dict, after: int, every: int, names: list[str]) -> None:
    t, phase = trace["t"], trace["phase"]
    starts = [i for i in range(1, len(t)) if phase[i] != phase[i - 1]]
    for i0 in starts:
        print(f"--- {phase[i0 - 1]} -> {phase[i0]} at t = {t[i0]:.4f} s")
        for i in range(i0 - 1, min(i0 + after, len(t)), every):
            k = int((trace["independent"][i] >= 0).sum())
            ind = " ".join(names[j] for j in trace["independent"][i, :k])
            bind = [
                f"{lab} ({val:.0f} N)" if np.isfinite(val) else lab
                for lab, sl, val in zip(
                    trace["row_label"][i], trace["row_slack"][i], trace["row_value"][i], strict=True
                )
                if lab and np.isfinite(sl) and sl <= 1e-6 * max(1.0, abs(val) if np.isfinite(val) else 1.0)
            ]
            print(
                f"{t[i]:.4f} {phase[i]:11s} ({ind}) |tau_d| {np.linalg.norm(trace['tau_d'][i, :k]):6.1f} N m"
                f"  M a_r {np.round(trace['inertia'][i, :k], 1).tolist()}"
                f"  tau_d - prev {np.round(trace['tau_d'][i, :k] - trace['tau_previous'][i, :k], 1).tolist()}"
                f"  a_d {np.round(trace['a_desired'][i, :k], 2).tolist()}"
                f"  P_Ld {np.round(trace['P_Ld'][i], 0).tolist()}"
                f"  binding: {', '.join(bind) or 'none'}"
            )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_walk_arguments(ap)
    ap.add_argument("--out", default=None, metavar="DIR", help="also write the walk's files here")
    ap.add_argument("--window", required=True, metavar="T0:T1", help="the samples to trace [s]")
    ap.add_argument("--trace", default=None, metavar="FILE", help="write the trace (.npz)")
    ap.add_argument("--after", type=int, default=12, help="samples printed after each switch (default 12)")
    ap.add_argument("--every", type=int, default=2, help="print every k-th of them (default 2)")
    args = ap.parse_args(argv)
    try:
        t0, t1 = (float(x) for x in args.window.split(":"))
    except ValueError:
        ap.error(f"--window {args.window!r}: expected T0:T1 in seconds, e.g. 2.150:2.165")
    if not t0 < t1:
        ap.error(f"--window {args.window!r}: expected T0 < T1")
    if args.after < 1 or args.every < 1:
        ap.error("--after and --every: expected integers >= 1")
    from exo_pin.walk import run_walk

    params = walk_parameters(args)
    tracer = Tracer(t0, t1)
    with tracer.installed():
        result = run_walk(params, out_dir=args.out, progress=False)
    trace = tracer.arrays()
    if args.trace:
        Path(args.trace).parent.mkdir(parents=True, exist_ok=True)
        np.savez(args.trace, **trace)
    print(f"walk: {'completed' if result.error is None else result.error}; {len(trace['t'])} samples traced")
    model = ExoModel.from_urdf().model  # the coordinates' names, in q's order
    _print_switches(trace, args.after, args.every, [model.names[j] for j in range(1, model.njoints)])
    return 0


if __name__ == "__main__":
    sys.exit(main())
