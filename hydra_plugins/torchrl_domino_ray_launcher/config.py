"""``hydra/launcher=ray``: its options, registered in Hydra's ConfigStore when Hydra discovers plugins.

Hydra's own Ray launcher (``hydra-ray-launcher`` 1.2.2) pins ``cloudpickle<3``, below the cloudpickle
that torchrl needs, and pulls in boto3 for its AWS mode, so it does not install beside our pins. This one
uses only Ray's core task API (``ray.init``, ``ray.remote``): the same grid runs on a laptop's local
Ray runtime or on any cluster ``ray.init(address=...)`` reaches.
"""

# No `from __future__ import annotations`: Hydra execs plugin modules outside sys.modules, where
# dataclasses cannot resolve string annotations.
from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore


@dataclass
class RayLauncherConf:
    """Options of ``hydra/launcher=ray`` (``hydra.launcher.<name>=...`` on the command line).

    Attributes:
        address: the cluster to join: ``null`` starts a local Ray runtime for the sweep (or joins the
            one ``RAY_ADDRESS`` names), ``auto`` joins the cluster started on this node with
            ``ray start``, ``<host>:<port>`` a head node's GCS, ``ray://<host>:10001`` a Ray client.
        num_cpus: CPUs Ray reserves per run; it also sets the run's torch threads.
        num_gpus: GPUs Ray reserves per run (0: CPU only).
        max_retries: how often Ray reruns a run whose worker or node died; a rerun continues from the
            run's last checkpoint.
        init: further ``ray.init`` keyword arguments, e.g. ``{runtime_env: {working_dir: .}}``.
    """

    _target_: str = "hydra_plugins.torchrl_domino_ray_launcher.ray_launcher.RayLauncher"
    address: str | None = None
    num_cpus: float = 1
    num_gpus: float = 0
    max_retries: int = 3
    init: dict[str, Any] = field(default_factory=dict)


ConfigStore.instance().store(
    group="hydra/launcher", name="ray", node=RayLauncherConf, provider="torchrl_domino"
)
