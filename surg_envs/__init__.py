"""surg-envs: Gymnasium MuJoCo environments for autonomous robot-assisted surgery.

Importing this package registers every environment under the ``SurgEnvs/`` namespace, e.g.
``gymnasium.make("SurgEnvs/TrocarTeleop-v0")``. It does not import torch.
"""

from surg_envs.registration import ENVS, env_ids, register_all

__version__ = "0.1.0"
__all__ = ["ENVS", "env_ids", "register_all", "__version__"]

register_all()
