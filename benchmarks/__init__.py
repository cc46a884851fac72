"""Throughput, scaling, peers and the GPU stages (`benchmarks/RESULTS.md`)."""

from __future__ import annotations


def device_fields() -> dict:
    """The card (or CPU) and the jax version, the two fields every benchmark's JSON starts with."""
    import jax

    dev = jax.devices()[0]
    return {"device": getattr(dev, "device_kind", dev.platform), "jax": jax.__version__}
