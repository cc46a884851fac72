"""Numpy-only runtime for exported policies (no JAX, no flax, nothing else from arc_jax).

    from arc_jax.bridge import load_policy, Sim2RealPolicy, JACO
    policy = load_policy("policy.npz")   # obs [o] or [B, o] -> action [a] or [B, a]

See docs/EXPORT.md for the file format and the real-robot loop.
"""

from arc_jax.bridge.policy import (
    FORMAT,
    VERSION,
    NumpyPolicy,
    PolicyFileError,
    load_policy,
    read_policy_file,
    write_policy_file,
)
from arc_jax.bridge.sim2real import JACO, Sim2RealConfig, Sim2RealPolicy

__all__ = [
    "FORMAT",
    "JACO",
    "VERSION",
    "NumpyPolicy",
    "PolicyFileError",
    "Sim2RealConfig",
    "Sim2RealPolicy",
    "load_policy",
    "read_policy_file",
    "write_policy_file",
]
