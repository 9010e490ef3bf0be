"""The exported policy (``swarmwall export``) as a robot's :data:`~swarmwall.robot.controllers.Policy`,
run by onnxruntime on one observation at a time."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarmwall.errors import ConfigError
from swarmwall.robot.params import value_problem

FORMAT = "swarmwall-onnx-policy"  # the ``format`` of ``rl.export``'s metadata


class OnnxPolicy:
    """Greedy mode of an exported ONNX policy. ``k``, ``uwb_range`` and ``modes`` (the mode names
    of the controller it was trained for) are read from the model's metadata (checked: an exported
    swarmwall policy, values in the config's ranges); ``RLController`` refuses robot parameters
    that disagree with them and runs the policy's mode set."""

    def __init__(self, path: str | Path, threads: int = 1):
        try:
            import onnxruntime as ort
        except ImportError:
            raise ImportError("the RL controller on a robot needs onnxruntime: pip install onnxruntime") from None
        self.path = Path(path)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])
        except Exception as err:  # onnxruntime's own exception types, one per kind of damage
            raise ConfigError(f"{path}: not a loadable ONNX model ({type(err).__name__})") from None
        self.metadata = dict(self.session.get_modelmeta().custom_metadata_map)
        if self.metadata.get("format") != FORMAT:
            raise ConfigError(f"{path}: not a policy exported by `swarmwall export` (format "
                              f"{self.metadata.get('format')!r})")
        self.k = _meta_number(self.metadata, "k", int, path)
        self.uwb_range = _meta_number(self.metadata, "uwb_range", float, path)
        self.modes = tuple(self.metadata.get("modes", "").split(",")) if self.metadata.get("modes") else None

    def q_values(self, tokens: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """(B, len(modes)) Q-values of tokens (B, K, 3) float32 and mask (B, K) bool."""
        return self.session.run(["q_values"], {"tokens": tokens, "mask": mask})[0]

    def __call__(self, tokens: np.ndarray, mask: np.ndarray) -> int:
        return int(self.session.run(["action"], {"tokens": tokens, "mask": mask})[0][0])


def _meta_number(meta: dict, name: str, cast, path) -> int | float:
    try:
        v = cast(meta[name])
    except (KeyError, ValueError):
        raise ConfigError(f"{path}: its metadata has no valid {name} ({meta.get(name)!r})") from None
    if problem := value_problem(name, v, integral=cast is int):
        raise ConfigError(f"{path}: its metadata's {problem}")
    return v
