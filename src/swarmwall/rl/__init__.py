"""The learned half of the RL-FSM hybrid: Q-network, replay buffer, DQN training, checkpoints, policy.

This subpackage needs the ``rl`` extra (PyTorch); nothing outside it (and the ``train`` /
``evaluate`` commands) imports torch, so the simulator works without it.
"""

from __future__ import annotations


def require_torch():
    """Import torch or raise a one-line error that says how to install it."""
    try:
        import torch
    except ImportError:
        from swarmwall.errors import UserError

        raise UserError("the RL controller needs PyTorch: pip install 'swarmwall[rl]'") from None
    return torch
