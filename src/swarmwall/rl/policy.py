"""Greedy policies from trained Q-networks, for ``simulate --controller rl`` and evaluation.

``load_policy(None)`` loads the policy shipped in ``swarmwall/policies/``; a path may name a policy
file, a training checkpoint, or a run directory holding either. Its ``precision`` picks the
arithmetic: "fp32" is ``GreedyPolicy`` (``rl.greedy``), the exact fp32 torch network (folded) that the
recorded results were made with; "bf16", "table" and "auto" (the default: bf16 where the CPU has
AMX, the fp32 table elsewhere) are ``rl.fused.FusedPolicy``. Both kinds carry ``precision`` and ``backend`` ("torch" or
"fused") for the manifests.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from pydantic import ValidationError

from swarmwall.config import RLConfig
from swarmwall.controllers.spec import MAX_STATES
from swarmwall.rl import require_torch

torch = require_torch()  # the entry point of `simulate --controller rl`: a one-line error without torch

from swarmwall.rl.checkpoint import (  # noqa: E402
    CHECKPOINT_FORMAT,
    CHECKPOINT_NAME,
    POLICY_FORMAT,
    POLICY_NAME,
    CheckpointError,
    load,
    stored_config,
)
from swarmwall.rl.network import QNetwork  # noqa: E402

LOAD_PRECISIONS = ("auto", "fp32", "bf16", "table")  # of load_policy / controller.precision

from swarmwall.rl.greedy import GreedyPolicy  # noqa: E402  (re-exported: the fp32 policy)


def network_from_payload(data: dict, source: str) -> QNetwork:
    """The Q-network of a loaded policy file or checkpoint. Its shape is validated like a config's
    (``rl.hidden``, ``rl.heads``, ``rl.dropout``) before anything is allocated, so a plausible but
    wrong payload (heads = 0, hidden = 10**9) is refused with one line."""
    try:
        shape = {k: data[k] for k in ("hidden", "heads", "dropout")}
    except KeyError as err:
        raise CheckpointError(f"{source}: no {err.args[0]!r} entry (damaged or foreign file)") from None
    try:
        rl = RLConfig(**{k: v.item() if isinstance(v, torch.Tensor) and v.numel() == 1 else v
                         for k, v in shape.items()})
    except ValidationError as err:
        e = err.errors()[0]
        where = ".".join(str(x) for x in e["loc"]) or "network shape"
        raise CheckpointError(f"{source}: implausible network shape: {where}: "
                              f"{e['msg'].removeprefix('Value error, ')}") from None
    try:
        # one output per mode of the controller it was trained for (4: rl, 5: rl_seek)
        n_actions = int(data["net"]["head.weight"].shape[0])
        if not 1 <= n_actions <= MAX_STATES:
            raise ValueError(f"{n_actions} outputs, not 1..{MAX_STATES} modes")
        net = QNetwork(hidden=rl.hidden, heads=rl.heads, dropout=rl.dropout, n_actions=n_actions)
        net.load_state_dict(data["net"])
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as err:
        raise CheckpointError(f"{source}: network weights do not match the Q-network "
                              f"({type(err).__name__}: {str(err).splitlines()[0][:120]})") from None
    return net.eval()


# The shipped policy that ``path=None`` means: the paper config, seed 0 (the files at the top of
# swarmwall/policies/). Other shipped policies live in swarmwall/policies/NAME/ (policy.pt and its
# manifest.json) and are selected by NAME.
DEFAULT_SHIPPED = "paper"


def _policies_dir() -> Path:
    return Path(str(resources.files("swarmwall") / "policies"))


def shipped_policies() -> dict[str, Path]:
    """The shipped policies by name: their policy files (``DEFAULT_SHIPPED`` plus every
    subdirectory of swarmwall/policies/ holding a policy file)."""
    root = _policies_dir()
    out = {DEFAULT_SHIPPED: root / POLICY_NAME}
    if root.is_dir():
        out.update({d.name: d / POLICY_NAME for d in sorted(root.iterdir()) if (d / POLICY_NAME).is_file()})
    return out


def shipped_policy_path(name: str = DEFAULT_SHIPPED) -> Path:
    return shipped_policies()[name]


def resolve_path(path: str | Path | None) -> Path:
    """The policy or checkpoint file of ``path``: None (the default shipped policy), the NAME of a
    shipped policy, a file, or a run directory holding policy.pt or checkpoint.pt."""
    shipped = shipped_policies()
    if path is None or (isinstance(path, str) and path in shipped and not Path(path).exists()):
        p = shipped[DEFAULT_SHIPPED if path is None else path]
        if not p.is_file():
            raise CheckpointError(f"no shipped policy {path or DEFAULT_SHIPPED!r} in this installation ({p}); "
                                  "pass --policy PATH")
        return p
    p = Path(path)
    if not p.exists() and isinstance(path, str) and "/" not in path and not path.endswith(".pt"):
        raise CheckpointError(f"no shipped policy or file {path!r} (shipped: {', '.join(shipped)})")
    if p.is_dir():
        for name in (POLICY_NAME, CHECKPOINT_NAME):
            if (p / name).is_file():
                return p / name
        raise CheckpointError(f"{p} holds neither {POLICY_NAME} nor {CHECKPOINT_NAME}")
    return p


def load_network(path: str | Path | None) -> tuple[QNetwork, dict]:
    """The network of a policy file / checkpoint / run directory (None: shipped) and its metadata
    (everything in the file but the weights)."""
    p = resolve_path(path)
    data = load(p, (POLICY_FORMAT, CHECKPOINT_FORMAT))
    meta = {k: v for k, v in data.items() if k in ("format", "version", "hidden", "heads", "dropout", "steps")}
    if "config" in data:
        meta["config"] = stored_config(data, p)
    return network_from_payload(data, str(p)), meta


def make_policy(net: QNetwork, precision: str = "auto"):
    """The greedy policy of ``net`` in one of LOAD_PRECISIONS (see the module docstring)."""
    if precision not in LOAD_PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(LOAD_PRECISIONS)}, got {precision!r}")
    if precision == "fp32":
        return GreedyPolicy(net)
    from swarmwall.rl.fused import FusedPolicy, default_precision

    return FusedPolicy(net, default_precision() if precision == "auto" else precision)


def is_loaded_policy(policy) -> bool:
    """Whether ``policy`` is one that ``load_policy`` makes (not an injected callable)."""
    from swarmwall.rl.fused import FusedPolicy

    return isinstance(policy, GreedyPolicy | FusedPolicy)


def load_policy(path: str | Path | None = None, precision: str = "auto"):
    """The greedy policy of ``path`` (None: the shipped one) in ``precision`` (LOAD_PRECISIONS)."""
    net, _ = load_network(path)
    return make_policy(net, precision)


def policy_for(cfg, policy=None):
    """The policy ``cfg``'s controller needs: ``policy`` if given, else ``cfg.controller.policy``
    (None: the shipped one) in ``cfg.controller.precision``; None for controllers that take no policy."""
    from swarmwall.controllers import get_controller

    if not get_controller(cfg.controller.name).needs_policy:
        return None
    return policy if policy is not None else load_policy(cfg.controller.policy, cfg.controller.precision)
