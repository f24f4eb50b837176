"""cvtgym environments.

Importing this package registers the Gymnasium ids (and nothing else):

* ``cvtgym/CVT-TC-v2``, ``cvtgym/CVPST-v2``: follow a drive cycle, least fuel while tracking;
* ``cvtgym/CVT-TC-LockUp-v2``: the CVT-TC with the converter's lock-up clutch as a second action
  (``lockup="agent"``: ``a[1] > 0`` closes it; the controller refuses it below the minimum turbine
  speed);
* ``cvtgym/CVT-TC-Launch-v2``, ``cvtgym/CVPST-Launch-v2``: wide-open-throttle launch, most
  distance in 20 s.

Tools that only take an id can use ``gymnasium.make("cvtgym:cvtgym/CVT-TC-v2")``.
``cvtgym.envs.physics`` is the powertrain core (numpy records, numba kernels).
"""

from gymnasium.envs.registration import register, registry

ENV_IDS = {
    "cvtgym/CVT-TC-v2": {"transmission": "cvt-tc", "task": "cycle"},
    "cvtgym/CVPST-v2": {"transmission": "cvpst", "task": "cycle"},
    "cvtgym/CVT-TC-LockUp-v2": {"transmission": "cvt-tc", "task": "cycle", "lockup": "agent"},
    "cvtgym/CVT-TC-Launch-v2": {"transmission": "cvt-tc", "task": "launch"},
    "cvtgym/CVPST-Launch-v2": {"transmission": "cvpst", "task": "launch"},
}

for _id, _kwargs in ENV_IDS.items():
    if _id not in registry:
        register(id=_id, entry_point="cvtgym.envs.cvt_env:CvtRatioEnv",
                 vector_entry_point="cvtgym.envs.vector:CvtRatioVectorEnv",
                 kwargs=dict(_kwargs))



def id_settings(env_id: str) -> dict[str, str]:
    """The env settings an id fixes beyond its transmission and task (``lockup`` for the lock-up
    id): what ``gym.make(env_id)`` passes to the env on top of the config."""
    return {k: v for k, v in ENV_IDS[env_id].items() if k not in ("transmission", "task")}


__all__ = ["ENV_IDS", "id_settings"]
