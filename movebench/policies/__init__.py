"""Chunk policies for MoveBench (SPEC §7): one protocol, observation in, chunk out.

:mod:`movebench.policies.base` holds the protocol (:class:`ChunkPolicy`,
:class:`StochasticChunkPolicy`) and the observation snapshot (:class:`Snapshot`) every
policy and execution wrapper reads.
"""
from movebench.policies.base import (
    ACTION_DIM,
    STATE_DIM,
    STATE_LAYOUT,
    ChunkPolicy,
    PolicyOutputError,
    Snapshot,
    StochasticChunkPolicy,
    check_chunk,
    check_chunks,
    chunk_size_of,
)

__all__ = [
    "ACTION_DIM",
    "ChunkPolicy",
    "PolicyOutputError",
    "STATE_DIM",
    "STATE_LAYOUT",
    "Snapshot",
    "StochasticChunkPolicy",
    "check_chunk",
    "check_chunks",
    "chunk_size_of",
]
