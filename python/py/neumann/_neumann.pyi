"""Type stubs of the native module neumann._neumann (re-exported by `neumann`).

Shapes: n patches, K+1 bounce terms (k = 0..K), H×W pixels, 3 channels
(linear RGB). Radiance is patch-averaged outgoing radiance, W/(m²·sr);
lengths are scene units.
"""

import os
from typing import Any, Literal, Mapping, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt
import scipy.sparse

__version__: str

class NeumannError(ValueError):
    """An error of neumann's input; the text is the command line's message."""

class SceneError(NeumannError):
    """A scene (file, dict or built-in parameter) is invalid."""

class ConfigError(NeumannError):
    """A setting is invalid; the message names it by its flag (`--patches`)."""

class RefusedError(NeumannError):
    """The work cannot be done as asked (memory, a divergent series)."""

SceneLike = Union[str, os.PathLike[str], Mapping[str, Any], "Scene"]
Colour = Union[float, Sequence[float]]
SetParams = Optional[Mapping[str, Union[str, float, Sequence[float]]]]
SolverName = Literal["neumann", "jacobi", "gauss-seidel", "southwell", "lu"]
ModeName = Literal["continuous", "discrete"]
StrategyName = Literal["mis", "light", "cosine", "uniform-hemisphere"]

class Scene:
    """A loaded, checked scene (immutable)."""

    @property
    def source(self) -> str:
        """A file path, `builtin:NAME` or `<dict>`."""
    @property
    def surfaces(self) -> list[str]:
        """Surface names, in surface order."""
    @property
    def surface_materials(self) -> list[str]:
        """Each surface's material name, in surface order."""
    @property
    def materials(self) -> dict[str, dict[str, Any]]:
        """`{name: {"albedo": (r, g, b), "emission": (r, g, b), "bsdf": str | None}}`."""
    @property
    def camera(self) -> Optional[dict[str, Any]]:
        """`{"eye", "look_at", "up", "fov_deg", "resolution"}` or None."""
    def with_material(
        self, name: str, *, albedo: Optional[Colour] = None, emission: Optional[Colour] = None
    ) -> Scene:
        """A copy with material `name`'s albedo and/or emission replaced."""

class Patches:
    """The patches of a discretised scene, in the order of the command's JSON."""

    def __len__(self) -> int: ...
    @property
    def scene(self) -> Scene: ...
    @property
    def areas(self) -> npt.NDArray[np.float64]:
        """`(n,)` areas Aᵢ, scene units²."""
    @property
    def albedo(self) -> npt.NDArray[np.float64]:
        """`(n, 3)` albedo ρᵢ."""
    @property
    def emission(self) -> npt.NDArray[np.float64]:
        """`(n, 3)` emitted radiance Leᵢ, W/(m²·sr)."""
    @property
    def centroids(self) -> npt.NDArray[np.float64]:
        """`(n, 3)` centroids."""
    @property
    def normals(self) -> npt.NDArray[np.float64]:
        """`(n, 3)` unit front normals."""
    @property
    def corners(self) -> npt.NDArray[np.float64]:
        """`(n, 4, 3)` corners (a triangle's 4th repeats its 3rd)."""
    @property
    def surface_index(self) -> npt.NDArray[np.int64]:
        """`(n,)` index into `scene.surfaces`."""
    @property
    def surfaces(self) -> list[str]:
        """Each patch's surface name (the JSON's `surface`)."""

class Operator:
    """K = R∘T of a discretised scene: T (form factors) and R = diag(ρ) apart."""

    def __len__(self) -> int: ...
    @property
    def patches(self) -> Patches: ...
    @property
    def scene(self) -> Scene: ...
    def t(self, *, dense: bool = False) -> Union[scipy.sparse.csr_array, npt.NDArray[np.float64]]:
        """T `(n, n)`, Fᵢⱼ (row i receives from column j): CSR, or dense float64."""
    @property
    def row_sums(self) -> npt.NDArray[np.float64]:
        """`(n,)` Σⱼ Fᵢⱼ."""
    @property
    def spectral_radius(self) -> float:
        """ρ(K), the largest channel's estimate."""
    @property
    def spectral_radius_channels(self) -> dict[str, Any]:
        """`{"estimate", "lower", "upper": [r, g, b], "iterations": int}`."""
    @property
    def emission(self) -> npt.NDArray[np.float64]:
        """`(n, 3)` Le."""
    @property
    def albedo(self) -> npt.NDArray[np.float64]:
        """`(n, 3)` ρ, the diagonal of R."""
    @property
    def config(self) -> dict[str, Any]:
        """The operator configuration (the JSON's `operator_config`)."""
    def with_albedo(self, albedo: npt.ArrayLike) -> Operator:
        """The same T with R replaced by `albedo` `(n, 3)`."""
    def solve(
        self,
        *,
        bounces: int = 8,
        solver: SolverName = "neumann",
        tol: float = 1e-10,
        max_iterations: int = 100_000,
    ) -> Solution:
        """Solves L = Le + K L with this operator."""

class Solution:
    """A solve: per-bounce terms, the total, the solver's record."""

    @property
    def bounces(self) -> npt.NDArray[np.float64]:
        """`(K+1, n, 3)` Lₖ = Kᵏ Le, W/(m²·sr)."""
    @property
    def total(self) -> npt.NDArray[np.float64]:
        """`(n, 3)` L = Σₖ Lₖ, W/(m²·sr)."""
    @property
    def residual_history(self) -> npt.NDArray[np.float64]:
        """‖Le + K x − x‖/‖Le‖ per iteration."""
    @property
    def operator(self) -> Operator: ...
    @property
    def patches(self) -> Patches: ...
    @property
    def spectral_radius(self) -> float: ...
    @property
    def solver(self) -> str: ...
    @property
    def iterations(self) -> int: ...
    @property
    def converged(self) -> bool: ...
    @property
    def seconds(self) -> float: ...
    def to_dict(self) -> dict[str, Any]:
        """The command's JSON (without its `run` record)."""

def load_scene(scene: SceneLike, *, set: SetParams = None, allow_nonphysical: bool = False) -> Scene:
    """A built-in name, TOML file path or dict in the TOML schema, checked."""

def discretise(
    scene: SceneLike,
    *,
    patches: Optional[int] = None,
    patch_size: Optional[float] = None,
    set: SetParams = None,
    allow_nonphysical: bool = False,
) -> Patches:
    """Cuts the scene into patches (default about 1000)."""

def build_operator(
    scene: SceneLike,
    *,
    patches: Optional[int] = None,
    patch_size: Optional[float] = None,
    seed: int = 1,
    visibility_rays: Optional[int] = None,
    exact_occluders: Optional[int] = None,
    set: SetParams = None,
    allow_nonphysical: bool = False,
) -> Operator:
    """The operator `neumann solve` builds before solving."""

def solve(
    scene: SceneLike,
    *,
    patches: Optional[int] = None,
    patch_size: Optional[float] = None,
    bounces: int = 8,
    solver: SolverName = "neumann",
    seed: int = 1,
    tol: float = 1e-10,
    max_iterations: int = 100_000,
    visibility_rays: Optional[int] = None,
    exact_occluders: Optional[int] = None,
    set: SetParams = None,
    allow_nonphysical: bool = False,
) -> Solution:
    """`neumann solve SCENE`, bit for bit."""

def render(
    scene: SceneLike,
    *,
    spp: int = 64,
    max_bounces: int = 8,
    mode: ModeName = "continuous",
    patches: Optional[int] = None,
    patch_size: Optional[float] = None,
    seed: int = 1,
    strategy: StrategyName = "mis",
    light_samples: int = 1,
    all_lights: bool = False,
    rr_depth: int = 3,
    max_depth: int = 1000,
    set: SetParams = None,
    allow_nonphysical: bool = False,
) -> dict[str, Any]:
    """`neumann render`: `bounces` `(K+1, H, W, 3)` float32, `rest`, `total`,
    `stderr_total` `(H, W, 3)`, `spp`, `paths`, `rays`, `seconds`,
    `mean_total`, `config`."""

def probe(
    scene: SceneLike,
    *,
    samples: int = 1024,
    max_bounces: int = 8,
    mode: ModeName = "discrete",
    patches: Optional[int] = None,
    patch_size: Optional[float] = None,
    seed: int = 1,
    strategy: StrategyName = "mis",
    light_samples: int = 1,
    all_lights: bool = False,
    rr_depth: int = 3,
    max_depth: int = 1000,
    set: SetParams = None,
    allow_nonphysical: bool = False,
) -> dict[str, Any]:
    """The patch probe: `mean`, `stderr` `(K+1, n, 3)`, `rest_mean`,
    `rest_stderr` `(n, 3)`, `nonzero` `(K+2, n)`, `samples`, `rays`,
    `seconds`, `config`."""

def crosscheck(
    scene: SceneLike,
    *,
    mode: ModeName = "discrete",
    samples: int = 32000,
    bounces: int = 5,
    alpha: float = 0.01,
    patches: Optional[int] = None,
    patch_size: Optional[float] = None,
    seed: int = 1,
    levels: int = 1,
    visibility_rays: Optional[int] = None,
    exact_occluders: Optional[int] = None,
    camera: bool = False,
    camera_resolution: int = 48,
    spp: int = 4096,
    set: SetParams = None,
    allow_nonphysical: bool = False,
) -> dict[str, Any]:
    """`neumann crosscheck --json` as a dict, plus `exit_code`."""
