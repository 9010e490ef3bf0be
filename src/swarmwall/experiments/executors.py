"""Where chunks run: in this process (``local``) or as tasks on a Ray cluster (``ray``).

Both only compute; the :class:`~swarmwall.experiments.runner.Runner` in the driver writes every
result. A chunk's rows depend only on (config, seed, replications), so both give identical files.
"""

from __future__ import annotations

from collections.abc import Iterator

from swarmwall import runtime
from swarmwall.experiments.chunks import ChunkResult, simulate_chunk, warm_up
from swarmwall.experiments.plan import Chunk, ExperimentError, Plan
from swarmwall.experiments.runner import ChunkProgress
from swarmwall.simulation import Policy


class LocalExecutor:
    """One chunk after another in this process.

    Parallelism comes from inside the kernels (numba ``prange`` over the chunk's replications,
    ``threads`` of them, default all cores) and from torch's intra-op threads in the RL policy
    (default: the physical cores; ``threads`` sets both). The two never run at the same time, so
    they share the cores instead of competing; no worker processes are spawned, since they would
    compete with both. On a machine shared with other jobs ``threads=1`` can be faster
    (docs/reproduction.md).
    """

    name = "local"

    def __init__(self, threads: int | None = None):
        self.threads = threads

    def run(self, plan: Plan, chunks: list[Chunk], policy: Policy | None,
            progress: ChunkProgress) -> Iterator[ChunkResult]:
        with runtime.threads(numba=self.threads, torch=self.threads):
            warm_up(plan, chunks, policy)
            for ch in chunks:
                progress.chunk_started(ch)
                yield simulate_chunk(plan, ch, policy, progress=lambda k, ch=ch: progress.steps(ch, k))


def _ray_task(plan: Plan, chunk: Chunk, policy: Policy | None, threads: int) -> ChunkResult:
    """Body of a Ray task: pin the kernels' threads to the task's CPUs, then simulate."""
    runtime.set_threads(numba=threads, torch=threads)
    return simulate_chunk(plan, chunk, policy)


def import_ray():
    try:
        import ray
    except ImportError:
        raise ExperimentError("the ray executor needs Ray: pip install 'swarmwall[ray]' "
                              "(or use --executor local)") from None
    return ray


class RayExecutor:
    """Every chunk as one Ray task of ``cpus_per_task`` CPUs; results are gathered as they finish.

    ``address`` None starts (and afterwards stops) a local Ray instance unless one is already
    initialised in this process, which is then used as is.
    """

    name = "ray"

    def __init__(self, address: str | None = None, cpus_per_task: int = 1):
        if cpus_per_task < 1:
            raise ExperimentError("--cpus-per-task must be >= 1")
        self.address = address
        self.cpus_per_task = cpus_per_task

    def run(self, plan: Plan, chunks: list[Chunk], policy: Policy | None,
            progress: ChunkProgress) -> Iterator[ChunkResult]:
        ray = import_ray()
        started = False
        if not ray.is_initialized():
            try:
                ray.init(address=self.address, include_dashboard=False, log_to_driver=False)
            except (ConnectionError, RuntimeError, ValueError) as err:
                where = self.address or "a local instance"
                raise ExperimentError(f"cannot start or reach Ray at {where}: {err}") from None
            started = True
        pending: list = []
        try:
            task = ray.remote(num_cpus=self.cpus_per_task, max_retries=2)(_ray_task)
            try:
                plan_ref = ray.put(plan)
                policy_ref = ray.put(policy)
            except Exception as err:  # noqa: BLE001 - any serialisation failure, phrased for the user
                raise ExperimentError(f"cannot send the plan or RL policy to Ray workers: {err}") from None
            owner = {}
            for ch in chunks:
                ref = task.remote(plan_ref, ch, policy_ref, self.cpus_per_task)
                owner[ref] = ch
                pending.append(ref)
                progress.chunk_started(ch)
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                try:
                    res = ray.get(ready[0])
                except ray.exceptions.RayTaskError as err:
                    cause = err.cause if getattr(err, "cause", None) is not None else err
                    if isinstance(cause, ExperimentError):
                        raise cause from None
                    raise ExperimentError(f"Ray task for {owner[ready[0]].cell.id} {owner[ready[0]].id} "
                                          f"failed: {type(cause).__name__}: {cause}") from None
                yield res
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
            if started:
                ray.shutdown()
