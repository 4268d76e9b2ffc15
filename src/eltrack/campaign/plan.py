"""A campaign's work, planned: consecutive pending runs cut into chunks, one task each.

A chunk is one task on a Dask worker (:func:`eltrack.campaign.task.run_chunk`): the worker
builds each run's plant, reference and controller and simulates the chunk with the batched
kernel. Chunks are sized so that the workers' last ones finish close together and an
interruption loses little.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from .spec import Campaign

__all__ = ["ChunkTask", "chunk_tasks", "default_chunk_size", "plan_chunks"]


@dataclass(frozen=True)
class ChunkTask:
    """One chunk of consecutive runs, as sent to a worker.

    Attributes
    ----------
    scenario : dict
        The base scenario (``Scenario.model_dump``).
    runs : tuple of (int, dict)
        Run index and its dotted-key overrides of the base scenario.
    series_every : int
        Keep every k-th sample of ``p``, ``z1`` and the actuator force; 0 keeps none.
    threads : int
        Threads for the batch call (eltrack.sim.batch_kernel.run_batch).
    """

    scenario: dict[str, Any]
    runs: tuple[tuple[int, dict[str, Any]], ...]
    series_every: int = 0
    threads: int = 1


def plan_chunks(pending: Sequence[int], size: int, slots: int = 1) -> list[list[int]]:
    """Consecutive pending runs, cut into chunks of at most ``size``.

    Toward the end the chunks shrink, to no less than an eighth of ``size``: a chunk takes at
    most a ``2 * slots``-th of the runs not yet planned (guided self-scheduling, Polychronopoulos
    and Kuck, 1987). The workers' last chunks are then short and they finish close together,
    instead of one idling through another's last full chunk (docs/performance.md).
    """
    smallest = max(1, math.ceil(size / 8))
    left = len(pending)
    chunks: list[list[int]] = []
    for _, grp in itertools.groupby(enumerate(pending), key=lambda t: t[1] - t[0]):
        block = [i for _, i in grp]
        k = 0
        while k < len(block):
            take = min(size, max(smallest, math.ceil(left / (2 * max(1, slots)))))
            chunks.append(block[k : k + take])
            k += len(chunks[-1])
            left -= len(chunks[-1])
    return chunks


def default_chunk_size(runs: int, slots: int) -> int:
    """About twenty chunks per worker slot, between 1 and 100 runs each.

    Enough chunks that the last ones finish close together and an interruption loses
    little; few enough that the per-task cost (scheduling, one file each) stays small.
    """
    return max(1, min(100, math.ceil(runs / (20 * max(1, slots)))))


def chunk_tasks(
    campaign: Campaign, pending: Sequence[int], size: int, slots: int, threads: int
) -> list[ChunkTask]:
    """The tasks of :func:`plan_chunks`'s chunks, each with its runs' overrides."""
    base = campaign.scenario.model_dump(mode="python")
    return [
        ChunkTask(
            scenario=base,
            runs=tuple((i, campaign.overrides(i)) for i in block),
            series_every=campaign.spec.output.series_every,
            threads=threads,
        )
        for block in plan_chunks(pending, size, slots)
    ]
