"""The exported policy (``swarmwall export``) as a robot's :data:`~swarmwall.robot.controllers.Policy`,
run by onnxruntime on one observation at a time."""

from __future__ import annotations

from pathlib import Path

import numpy as np


class OnnxPolicy:
    """Greedy mode of an exported ONNX policy. ``k`` and ``uwb_range`` are read from the model's
    metadata, so that a robot can check its parameters against the policy's training."""

    def __init__(self, path: str | Path, threads: int = 1):
        try:
            import onnxruntime as ort
        except ImportError:
            raise ImportError("the RL controller on a robot needs onnxruntime: pip install onnxruntime") from None
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])
        self.metadata = dict(self.session.get_modelmeta().custom_metadata_map)
        self.k = int(self.metadata["k"])
        self.uwb_range = float(self.metadata["uwb_range"])

    def q_values(self, tokens: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """(B, 4) Q-values of tokens (B, K, 3) float32 and mask (B, K) bool."""
        return self.session.run(["q_values"], {"tokens": tokens, "mask": mask})[0]

    def __call__(self, tokens: np.ndarray, mask: np.ndarray) -> int:
        return int(self.session.run(["action"], {"tokens": tokens, "mask": mask})[0][0])
