"""Where development work runs: in this process, or as Ray tasks.

With ``--ray ADDRESS`` (or ``[execution] ray = "auto"`` in the protocol) the bank shards of
every regime and the per-checkpoint development — each predictor's training, each router's fit —
run as Ray tasks on that cluster (``"local"`` starts a Ray instance on this machine). A task runs
with the driver's torch and BLAS thread counts, so its arithmetic, and therefore every frozen
artifact, is byte-identical to what the local run writes (tested with a local Ray). The driver
keeps everything that is cheap or order-dependent: PCA, calibrators, decisions, thresholds, the
latency ledger and all writing.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import Any

from wmaudit.errors import MissingExtra


def threads() -> dict[str, int]:
    """This process's torch and BLAS thread counts, for tasks to run with."""
    import torch
    from threadpoolctl import threadpool_info

    blas = [p["num_threads"] for p in threadpool_info() if p.get("user_api") == "blas"]
    return {"torch": torch.get_num_threads(), "blas": max(blas) if blas else 1}


def run_with_threads(settings: dict[str, int], fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)`` with the given torch and BLAS thread counts (what a Ray task executes)."""
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(settings["torch"])
    with threadpool_limits(settings["blas"], user_api="blas"):
        return fn(*args)


class LocalExecutor:
    name = "local"

    def map(self, fn: Callable[..., Any], calls: Iterable[tuple[Any, ...]]) -> Iterator[Any]:
        """One call at a time, as the results are consumed."""
        return (fn(*args) for args in calls)

    def close(self) -> None:
        pass


class RayExecutor:
    """Ray tasks on the cluster at ``address`` (``"auto"``: the one this machine belongs to;
    ``"local"``: a new local instance); connects on first use."""

    name = "ray"

    def __init__(self, address: str):
        self.address = address
        self._started = False

    def connect(self) -> Any:
        try:
            import ray
        except ImportError:
            raise MissingExtra("--ray: Ray is not installed (pip install 'wmaudit[ray]')") from None
        if not ray.is_initialized():
            from wmaudit.plugins import ray_runtime_env

            options = {"include_dashboard": False, "log_to_driver": False, **ray_runtime_env()}
            if self.address == "local":
                ray.init(**options)
            else:
                ray.init(address=self.address, **options)
            self._started = True
        return ray

    def map(self, fn: Callable[..., Any], calls: Iterable[tuple[Any, ...]]) -> Iterator[Any]:
        """Every call submitted at once (its arguments go to the object store), results in order."""
        ray = self.connect()
        settings = threads()
        remote = ray.remote(run_with_threads).options(num_cpus=min(settings["torch"], _cluster_cpus(ray)))
        refs = [remote.remote(settings, fn, *args) for args in calls]
        return iter(ray.get(refs))

    def close(self) -> None:
        if self._started:
            import ray

            ray.shutdown()
            self._started = False


def _cluster_cpus(ray: Any) -> int:
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


def executor(ray: str | None) -> LocalExecutor | RayExecutor:
    return RayExecutor(ray) if ray else LocalExecutor()
