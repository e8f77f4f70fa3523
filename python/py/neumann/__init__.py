"""neumann from Python: operator-form light transport.

The rendering equation L = Le + K L made concrete: surfaces cut into
patches, the one-bounce operator K = R∘T built explicitly (T the form
factors, R the albedos), the Neumann series L = Σ Kᵏ Le summed bounce by
bounce, and a path tracer to check each bounce against.

Every function is the library function behind the matching ``neumann``
command, so the same settings give the same numbers bit for bit, and
errors carry the command's messages (flags such as ``--patches`` are the
keywords ``patches`` here).

Shapes: per-patch arrays are ``(n, …)`` in the patch order of
``neumann solve --json``; per-bounce arrays ``(K+1, n, 3)`` (bounce,
patch, channel r g b); images ``(K+1, H, W, 3)`` float32. Radiance is
patch-averaged outgoing radiance, W/(m²·sr).

>>> import neumann
>>> sol = neumann.solve("cornell", patches=1000)
>>> sol.bounces.shape, sol.total.shape
((9, 982, 3), (982, 3))
"""

from ._neumann import (
    ConfigError,
    NeumannError,
    Operator,
    Patches,
    RefusedError,
    Scene,
    SceneError,
    Solution,
    __version__,
    build_operator,
    crosscheck,
    discretise,
    load_scene,
    probe,
    render,
    solve,
)

__all__ = [
    "ConfigError",
    "NeumannError",
    "Operator",
    "Patches",
    "RefusedError",
    "Scene",
    "SceneError",
    "Solution",
    "__version__",
    "build_operator",
    "crosscheck",
    "discretise",
    "load_scene",
    "probe",
    "render",
    "solve",
]
