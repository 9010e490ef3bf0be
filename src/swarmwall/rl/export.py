"""The greedy policy as an ONNX model, for robots and other runtimes without torch.

The graph is the folded eval-mode network of ``rl.policy`` (``_fold``: BatchNorm folded into the
embedding, 1/sqrt(d) into the query projection, value, output and head projections into one map
per head), written op by op with ``onnx.helper`` rather than traced, so that it needs no exporter
and its ops are the ones the folded torch code runs:

    inputs   tokens (batch, k, 3) float32 = (d / UWB range, AoA / pi, same-swarm bit)
             mask   (batch, k) bool, True where a neighbour is present (any count 0..k)
    outputs  q      (batch, A) float32 Q-values of the modes (A is the network's number of actions,
                    ``head.out_features``: those of ``controllers.rl.MODES``, or of the controller it
                    was trained for, ``rl.controller``, named in the metadata)
             action (batch,) int64 = argmax q (the first of equal maxima, as torch and NumPy)

The graph follows ``rl.greedy._folded_q`` op for op (per-head products and accumulation in the
same order), so that its float32 rounding stays close to torch's.
``batch`` and ``k`` are symbolic (the policy is trained with k = 7; fewer neighbours are expressed
by the mask, not by a shorter k). The model's metadata records the format, the opset, k, the UWB
range the tokens are normalised by, the mode names and the source policy's SHA-256.
:func:`check` compares onnxruntime's Q-values and actions with torch's on given observations.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmwall.controllers import get_controller
from swarmwall.errors import UserError
from swarmwall.io import atomic_write_bytes
from swarmwall.robot.onnx_policy import FORMAT

VERSION = 1
OPSET = 17
# The check accepts |Q_onnx(o, a) - Q_torch(o, a)| <= TOLERANCE * max(1, max_a' |Q_torch(o, a')|):
# 1e-5 absolute for observations whose Q-values are small, relative to the observation's largest
# |Q| above 1. A plain absolute 1e-5 is below float32 rounding for the shipped policy, whose |Q|
# reach ~100 (one float32 step at 32 is 3.8e-6): there torch's own float32 Q-values differ from
# the float64 ones by 1.4e-5, and onnxruntime's exp and matrix kernels round differently from
# torch's, so the difference of two correct float32 implementations is of that order too.
TOLERANCE = 1e-5
CHECK_BATCH = 4096  # observations per onnxruntime / torch call of ``check`` (bounds its memory)


def require_onnx():
    try:
        import onnx
    except ImportError:
        raise UserError("exporting a policy needs onnx: pip install 'swarmwall[onnx]'") from None
    return onnx


def require_onnxruntime():
    try:
        import onnxruntime
    except ImportError:
        raise UserError("running an ONNX policy needs onnxruntime: pip install 'swarmwall[onnx]'") from None
    return onnxruntime


def build_model(folded: dict, metadata: dict[str, str]):
    """The ONNX ModelProto of a folded network (``rl.greedy._fold`` in float32)."""
    onnx = require_onnx()
    from onnx import TensorProto, helper, numpy_helper

    hid, nh = folded["hidden"], folded["heads"]
    width, n_act = folded["w_e"].shape[0], folded["b_head"].shape[0]  # the module's, through _fold
    consts: list = []

    def const(name: str, value) -> str:
        consts.append(numpy_helper.from_array(np.ascontiguousarray(value), name))
        return name

    def arr(t):
        return t.detach().float().cpu().numpy()

    def heads(key: str, axis: int):
        return np.concatenate([arr(t) for t in folded[key]], axis=axis)

    w_e = const("w_embed", arr(folded["w_e"]))  # (T, H)
    b_e = const("b_embed", arr(folded["b_e"]))
    c = const("c_any", arr(folded["c"]))
    b_head = const("b_head", arr(folded["b_head"]))
    const("zero", np.array(0.0, np.float32))
    const("one", np.array(1.0, np.float32))
    const("minus_inf", np.array(-np.inf, np.float32))
    const("axis1", np.array([1], np.int64))
    const("axis_last", np.array([-1], np.int64))
    const("rows3", np.array([-1, width], np.int64))  # (B * K, T): T = 3 token features
    const("rows_h", np.array([-1, hid], np.int64))

    n = helper.make_node
    nodes = [
        # per-token embedding (BatchNorm folded in) as one (B * K, T) x (T, H) product, ReLU, padded
        # tokens exactly zero; every step below follows rl.greedy._folded_q, op for op
        n("Shape", ["tokens"], ["shape_tok"]), n("Slice", ["shape_tok", "at0", "at2"], ["shape_bk"]),
        n("Concat", ["shape_bk", "minus1"], ["shape_bkh"], axis=0),
        n("Reshape", ["tokens", "rows3"], ["x2"]), n("Gemm", ["x2", w_e, b_e], ["e0"]), n("Relu", ["e0"], ["e1"]),
        n("Reshape", ["e1", "shape_bkh"], ["e2"]),
        n("Cast", ["mask"], ["mf"], to=TensorProto.FLOAT),
        n("Unsqueeze", ["mf", "axis_last"], ["mf3"]), n("Mul", ["e2", "mf3"], ["h"]),  # (B, K, H)
        n("Reshape", ["h", "rows_h"], ["hq"]),  # (B * K, H)
        n("ReduceSum", ["mf", "axis1"], ["count"], keepdims=1),  # (B, 1)
        n("Greater", ["count", "zero"], ["some"]), n("Cast", ["some"], ["any"], to=TensorProto.FLOAT),
        n("Not", ["mask"], ["absent"]), n("And", ["absent", "some"], ["key_pad"]),  # alone rows mask nothing
        n("Unsqueeze", ["key_pad", "axis1"], ["key_pad3"]),  # (B, 1, Kk)
        n("Max", ["count", "one"], ["count1"]), n("Div", ["mf", "count1"], ["qw"]),  # mean-pool weight per query
        n("Unsqueeze", ["qw", "axis1"], ["qw3"]),  # (B, 1, Kq)
        n("Mul", ["any", c], ["qc"]), n("Add", ["qc", b_head], ["acc0"]),
    ]
    const("at0", np.array([0], np.int64))
    const("at2", np.array([2], np.int64))
    const("minus1", np.array([-1], np.int64))
    for i in range(nh):
        wq = const(f"w_query{i}", arr(folded["w_q"][i]))  # (H, d), 1/sqrt(d) folded in
        bq = const(f"b_query{i}", arr(folded["b_q"][i]))
        wk = const(f"w_key{i}", arr(folded["w_k"][i]))
        bk = const(f"b_key{i}", arr(folded["b_k"][i]))
        ai = const(f"a_head{i}", arr(folded["a"][i]))  # (H, A)
        nodes += [
            n("Gemm", ["hq", wq, bq], [f"q{i}"]), n("Reshape", [f"q{i}", "shape_bkh"], [f"q3_{i}"]),
            n("Gemm", ["hq", wk, bk], [f"k{i}"]), n("Reshape", [f"k{i}", "shape_bkh"], [f"k3_{i}"]),
            n("Transpose", [f"k3_{i}"], [f"kt{i}"], perm=[0, 2, 1]),
            n("MatMul", [f"q3_{i}", f"kt{i}"], [f"s{i}"]),  # (B, Kq, Kk)
            n("Where", ["key_pad3", "minus_inf", f"s{i}"], [f"sm{i}"]),
            n("ReduceMax", [f"sm{i}"], [f"smax{i}"], axes=[-1], keepdims=1),
            n("Sub", [f"sm{i}", f"smax{i}"], [f"sd{i}"]), n("Exp", [f"sd{i}"], [f"ex{i}"]),
            n("ReduceSum", [f"ex{i}", "axis_last"], [f"es{i}"], keepdims=1),
            n("Div", [f"ex{i}", f"es{i}"], [f"att{i}"]),
            n("MatMul", ["qw3", f"att{i}"], [f"beta{i}"]),  # (B, 1, Kk)
            n("MatMul", [f"beta{i}", "h"], [f"g{i}"]), n("Reshape", [f"g{i}", "rows_h"], [f"g2_{i}"]),  # (B, H)
            n("MatMul", [f"g2_{i}", ai], [f"qa{i}"]),
            n("Add", [f"acc{i}", f"qa{i}"], [f"acc{i + 1}" if i + 1 < nh else "q_values"]),
        ]
    nodes.append(n("ArgMax", ["q_values"], ["action"], axis=1, keepdims=0))
    graph = helper.make_graph(
        nodes, "swarmwall_greedy_policy",
        [helper.make_tensor_value_info("tokens", TensorProto.FLOAT, ["batch", "k", width]),
         helper.make_tensor_value_info("mask", TensorProto.BOOL, ["batch", "k"])],
        [helper.make_tensor_value_info("q_values", TensorProto.FLOAT, ["batch", n_act]),
         helper.make_tensor_value_info("action", TensorProto.INT64, ["batch"])],
        initializer=consts)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="swarmwall",
                              doc_string="Greedy Q-network of the swarmwall RL-FSM hybrid (see metadata)")
    model.ir_version = min(model.ir_version, 9)  # readable by older runtimes too
    helper.set_model_props(model, {**metadata, "opset": str(OPSET)})
    onnx.checker.check_model(model, full_check=True)
    return model


def export(policy: str | Path | None, out: Path) -> dict[str, str]:
    """Write the greedy network of ``policy`` (a policy file, checkpoint or run dir; None: the
    shipped one) to ``out`` as ONNX; returns the metadata written into the model."""
    from swarmwall.config import load_config
    from swarmwall.rl.checkpoint import valid_config
    from swarmwall.rl.greedy import _fold
    from swarmwall.rl.policy import load_network, resolve_path

    torch = _torch()
    src = resolve_path(policy)
    net, meta = load_network(policy)
    # what the robot reads from the metadata comes from the file's config, validated as any config
    trained = valid_config(meta["config"], src) if "config" in meta else load_config()
    modes = get_controller(trained.rl.controller).states
    if len(modes) != net.head.out_features:
        raise UserError(f"{src}: {net.head.out_features} Q-values, but its controller "
                              f"{trained.rl.controller!r} has {len(modes)} modes")
    metadata = {
        "format": FORMAT, "version": str(VERSION), "source": src.name,
        "source_sha256": hashlib.sha256(src.read_bytes()).hexdigest(),
        "k": str(trained.sensing.k), "uwb_range": repr(trained.sensing.uwb_range),
        "hidden": str(net.hidden), "heads": str(net.heads), "modes": ",".join(modes),
        "inputs": "tokens (batch, k, 3) float32 = (d / uwb_range, AoA / pi, same-swarm bit); mask (batch, k) bool",
        "outputs": f"q_values (batch, {net.head.out_features}) float32; action (batch,) int64 = argmax",
    }
    model = build_model(_fold(net, torch.float32), metadata)
    atomic_write_bytes(Path(out), model.SerializeToString())
    return {**metadata, "opset": str(OPSET)}


def _torch():
    from swarmwall.rl import require_torch

    return require_torch()


def session(path: str | Path):
    """An onnxruntime session of an exported model, one thread (a robot's decision is one row)."""
    ort = require_onnxruntime()
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])


@dataclass
class CheckResult:
    """Agreement of the ONNX model with the torch policy on ``n`` observations."""

    n: int
    max_abs_diff: float
    max_scaled_diff: float  # max |Q_onnx - Q_torch| / max(1, the observation's max |Q_torch|)
    action_mismatches: int
    neighbour_counts: tuple[int, ...]  # the distinct numbers of present neighbours checked

    @property
    def ok(self) -> bool:
        return self.max_scaled_diff <= TOLERANCE and self.action_mismatches == 0

    def summary(self) -> str:
        counts = ",".join(str(c) for c in self.neighbour_counts)
        return (f"{self.n} observations ({counts} neighbours): max |Q_onnx - Q_torch| {self.max_abs_diff:.2e} "
                f"({self.max_scaled_diff:.2e} of max(1, max |Q| of its observation), tolerance {TOLERANCE:g}); "
                f"{self.action_mismatches} greedy actions differ")


def check_observations(tokens: np.ndarray, mask: np.ndarray) -> None:
    """Refuse (UserError) observations the model cannot take: tokens (M, K, 3) and mask (M, K), M >= 1,
    K in the config's range of ``sensing.k``."""
    from swarmwall.config import ConfigError, load_config

    if tokens.ndim != 3 or tokens.shape[2] != 3 or mask.shape != tokens.shape[:2] or len(tokens) == 0:
        raise UserError(f"observations must be tokens (M, K, 3) and mask (M, K) with M >= 1, got {tokens.shape} "
                        f"and {mask.shape}")
    try:
        load_config(None, [f"sensing.k={tokens.shape[1]}"])
    except ConfigError as err:
        raise UserError(f"observations with K = {tokens.shape[1]} neighbour slots: {err}") from None
    if not np.isfinite(tokens).all():
        raise UserError("observations hold non-finite tokens")


def check(path: str | Path, policy: str | Path | None, tokens: np.ndarray, mask: np.ndarray) -> CheckResult:
    """onnxruntime vs torch (the folded fp32 greedy policy, ``precision="fp32"``: the exact path the
    fp32 export is compared with) on tokens (M, K, 3) and mask (M, K): the largest Q-value
    difference and the number of differing greedy actions."""
    from swarmwall.rl.policy import load_policy

    tokens = np.ascontiguousarray(tokens, np.float32)
    mask = np.ascontiguousarray(mask, bool)
    check_observations(tokens, mask)
    greedy, sess = load_policy(policy, precision="fp32"), session(path)
    parts = []
    for s in range(0, len(tokens), CHECK_BATCH):
        t, m = tokens[s:s + CHECK_BATCH], mask[s:s + CHECK_BATCH]
        parts.append((*sess.run(["q_values", "action"], {"tokens": t, "mask": m}), greedy.q_values(t, m)))
    q_onnx, act_onnx, q_torch = (np.concatenate(x) for x in zip(*parts, strict=True))
    act_torch = q_torch.argmax(axis=-1)
    diff = np.abs(q_onnx - q_torch)
    return CheckResult(n=len(tokens), max_abs_diff=float(diff.max(initial=0.0)),
                       max_scaled_diff=float((diff / np.maximum(1.0, np.abs(q_torch).max(axis=-1, keepdims=True)))
                                             .max(initial=0.0)),
                       action_mismatches=int((act_onnx != act_torch).sum()),
                       neighbour_counts=tuple(int(c) for c in np.unique(mask.sum(axis=1))))


def record_observations(policy: str | Path | None, cases=(1, 3, 5), reps: int = 2, steps: int = 100, every: int = 10,
                        overrides: list[str] | None = None, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Observations (tokens (M, K, 3) float32, mask (M, K) bool) of every robot every ``every``
    steps of rollouts of the RL controller driven by ``policy``, one per case in ``cases``."""
    from swarmwall.config import load_config
    from swarmwall.rl.policy import load_network, load_policy
    from swarmwall.simulation import Session

    greedy = load_policy(policy, precision="fp32")
    stored = load_network(policy)[1].get("config", {})
    controller = stored.get("rl", {}).get("controller", "rl")  # the controller it was trained for
    toks, masks = [], []
    for case in cases:
        sets = [f"run.case={case}", f'controller.name="{controller}"', f"run.seed={seed}"] + list(overrides or [])
        cfg = load_config(None, sets)
        s = Session(cfg, reps, greedy, extra=False)
        for t in range(steps + 1):
            if t % every == 0:
                tok, m = s.observation()
                toks.append(tok.reshape(-1, *tok.shape[-2:]))
                masks.append(m.reshape(-1, m.shape[-1]))
            if t < steps:
                s.step()
    return np.concatenate(toks), np.concatenate(masks)
