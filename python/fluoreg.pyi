"""fluoreg: intensity-based 2D/3D registration of CT volumes to X-ray images.

Arrays use SimpleITK's index order: a volume is ``[k, j, i]`` (z slowest), an image
``[row, column]``. The CT frame is the volume file's own LPS frame; the world is the C-arm's
(x towards the patient's left, y posterior, z cranial); millimetres and degrees. A pose is six
parameters ``[tx, ty, tz, rx, ry, rz]`` (``world_from_ct(x) = R (x - c) + c + t``,
``R = Rx Ry Rz`` about the grid centre ``c``; with ``centre_at_isocentre`` the translation is
where the grid centre goes relative to the isocentre) or a 4x4 ``world_from_ct`` matrix.
Bad values raise ``ValueError`` (the message names the field), unusable files ``OSError``.
"""

from os import PathLike
from typing import Any, Callable, Literal, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

_Path = Union[str, PathLike]
_Pose = Union[Sequence[float], npt.ArrayLike]
_Spacing = Union[float, Tuple[float, float]]

class Volume:
    """A volume on its grid (LPS, mm), with how its values become attenuation."""

    def __init__(
        self,
        array: npt.ArrayLike,
        spacing: Tuple[float, float, float] = (1.0, 1.0, 1.0),
        origin: Tuple[float, float, float] = (0.0, 0.0, 0.0),
        direction: Optional[npt.ArrayLike] = None,
        *,
        values: str = "hu",
        mu_water: Optional[float] = None,
        min_hu: Optional[float] = None,
        centre_at_isocentre: bool = True,
    ) -> None:
        """From a ``[k, j, i]`` array (copied once); ``values`` ``"hu"`` or ``"mu"`` (1/mm);
        ``mu_water`` None is the library's 0.02 /mm."""
    @staticmethod
    def from_array(
        array: npt.ArrayLike,
        spacing: Tuple[float, float, float] = (1.0, 1.0, 1.0),
        origin: Tuple[float, float, float] = (0.0, 0.0, 0.0),
        direction: Optional[npt.ArrayLike] = None,
        *,
        values: str = "hu",
        mu_water: Optional[float] = None,
        min_hu: Optional[float] = None,
        centre_at_isocentre: bool = True,
    ) -> "Volume": ...
    @property
    def array(self) -> npt.NDArray[np.float32]:
        """``[k, j, i]``, read-only, sharing the volume's memory."""
    @property
    def shape(self) -> Tuple[int, int, int]: ...
    @property
    def spacing(self) -> Tuple[float, float, float]:
        """Along i, j, k, mm."""
    @property
    def origin(self) -> Tuple[float, float, float]:
        """The centre of voxel (0, 0, 0), LPS, mm."""
    @property
    def direction(self) -> npt.NDArray[np.float64]:
        """3x3, columns the i, j, k axes in LPS."""
    @property
    def values(self) -> str: ...
    @property
    def mu_water(self) -> float: ...
    @property
    def min_hu(self) -> Optional[float]: ...
    @property
    def centre_at_isocentre(self) -> bool: ...
    @property
    def centre(self) -> Tuple[float, float, float]:
        """The grid centre (every pose's rotation centre), LPS, mm."""
    def write(self, path: _Path) -> None:
        """As ``.nrrd``, ``.mha``, ``.nii`` or ``.nii.gz``, atomically."""

class Camera:
    """A pinhole X-ray camera in the world frame (pixels: column, row; integers are centres)."""

    @staticmethod
    def from_projection_matrix(p: npt.ArrayLike, width: int, height: int, pixel_spacing_mm: _Spacing) -> "Camera": ...
    @staticmethod
    def from_positioner(
        source_to_patient_mm: float,
        source_to_detector_mm: float,
        primary_deg: float,
        secondary_deg: float,
        width: int,
        height: int,
        pixel_spacing_mm: _Spacing,
    ) -> "Camera":
        """DICOM's C-arm geometry: the detector's angles, LAO and cranial positive."""
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    @property
    def pixel_spacing_mm(self) -> Tuple[float, float]: ...
    @property
    def sdd_mm(self) -> float: ...
    @property
    def source_mm(self) -> Tuple[float, float, float]: ...
    @property
    def projection_matrix(self) -> npt.NDArray[np.float64]:
        """3x4, world mm to homogeneous pixels."""
    def project(self, points: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """N x 3 world points to N x 2 pixels (NaN behind the source)."""

class CArm:
    """fluoreg's C-arm: primary angle moves the source towards the patient's left, secondary
    towards the head (degrees)."""

    sid_mm: float
    sdd_mm: float
    width: int
    height: int
    pixel_mm: float
    primary_deg: float
    secondary_deg: float
    principal_point_px: Optional[Tuple[float, float]]
    def __init__(
        self,
        sid_mm: float,
        sdd_mm: float,
        width: int,
        height: int,
        pixel_mm: float,
        primary_deg: float = 0.0,
        secondary_deg: float = 0.0,
        principal_point_px: Optional[Tuple[float, float]] = None,
    ) -> None: ...
    def camera(self) -> Camera: ...

class View:
    """One X-ray view: name, camera, target ``[row, column]``, optional mask (True = used)."""

    def __init__(
        self,
        name: str,
        camera: Union[Camera, CArm],
        image: npt.ArrayLike,
        mask: Optional[npt.ArrayLike] = None,
        weight: float = 1.0,
        intensity: str = "line-integral",
    ) -> None: ...
    @property
    def name(self) -> str: ...
    @property
    def camera(self) -> Camera: ...
    @property
    def image(self) -> npt.NDArray[np.float32]: ...
    @property
    def mask(self) -> Optional[npt.NDArray[np.bool_]]: ...
    @property
    def weight(self) -> float: ...
    @property
    def intensity(self) -> str: ...

class Result:
    """A registration's outcome; ``to_dict()`` is result.json's run record."""

    @property
    def pose(self) -> Tuple[float, float, float, float, float, float]:
        """In the volume's placement, as the start was given."""
    @property
    def world_from_ct(self) -> npt.NDArray[np.float64]: ...
    @property
    def ct_from_world(self) -> npt.NDArray[np.float64]: ...
    @property
    def final_cost(self) -> float: ...
    @property
    def drr_count(self) -> int: ...
    @property
    def wall_s(self) -> float: ...
    @property
    def confidence(self) -> dict: ...
    @property
    def verdict(self) -> str:
        """``"ok"``, ``"doubtful"`` or ``"failed"``."""
    @property
    def levels(self) -> list: ...
    @property
    def history(self) -> list: ...
    @property
    def tre_mm(self) -> Optional[float]: ...
    @property
    def initial_tre_mm(self) -> Optional[float]: ...
    @property
    def pe_px(self) -> Optional[float]: ...
    def to_dict(self) -> dict: ...
    def write_tfm(self, path: _Path) -> None:
        """ITK transform file holding ct_from_world (what 3D Slicer needs), atomically."""

class Case:
    """A case file loaded and checked as ``fluoreg register`` loads it."""

    @property
    def path(self) -> str: ...
    @property
    def volume(self) -> Volume: ...
    @property
    def views(self) -> list[View]: ...
    @property
    def start(self) -> Union[list[float], str]: ...
    @property
    def truth(self) -> Optional[list[float]]: ...
    @property
    def method(self) -> dict: ...

def read_volume(
    path: _Path,
    series_uid: Optional[str] = None,
    *,
    values: str = "hu",
    mu_water: Optional[float] = None,
    min_hu: Optional[float] = None,
    centre_at_isocentre: bool = True,
) -> Volume:
    """NIfTI, MetaImage, NRRD or a DICOM series folder, in LPS."""

def read_image(path: _Path, frame: int = 0) -> Tuple[npt.NDArray[np.float32], Optional[Tuple[float, float]]]:
    """PNG, TIFF, DICOM or 2D MetaImage: (array, pixel spacing or None)."""

class Tracker:
    """A fluoroscopy sequence followed frame by frame (docs/tracking.md): `update` registers
    the first frame from `start`, then tracks each next one from the frame before."""

    def __init__(
        self,
        volume: Volume,
        views: Sequence[View],
        start: Union[_Pose, Literal["global"]],
        method: Union[None, str, dict] = None,
        region: Optional[dict] = None,
        rays: int = 1024,
        max_iterations: int = 5,
    ) -> None: ...
    def update(self, images: Sequence[npt.ArrayLike], time_s: Optional[float] = None) -> dict:
        """One frame (an image per view): frame, time_s, status, lost, verdict, reasons, pose,
        world_from_ct, predicted_pose, cost, iterations, drrs_per_view, sd, wall_ms."""
    @property
    def lost(self) -> bool: ...

def phantom(seed: Optional[int] = None, dims: Optional[Tuple[int, int, int]] = None, voxel_mm: Optional[float] = None) -> Volume:
    """The built-in head phantom (mu, 1/mm)."""

def drr(
    volume: Volume,
    camera: Union[Camera, CArm],
    pose: _Pose,
    renderer: str = "siddon",
    intensity_i0: Optional[float] = None,
) -> npt.NDArray[np.float32]:
    """A DRR ``[row, column]`` of line integrals (or ``i0 exp(-L)``); GIL released."""

def time_drr(volume: Volume, camera: Union[Camera, CArm], pose: _Pose, renderer: str = "siddon", repeats: int = 10) -> list[float]:
    """Seconds of each of ``repeats`` renderings timed inside Rust (no Python overhead)."""

def register(
    volume: Volume,
    views: Sequence[View],
    start: Union[_Pose, Literal["global", "multistart"]],
    method: Union[None, str, dict] = None,
    truth: Optional[_Pose] = None,
    progress: Optional[Callable[[dict], Any]] = None,
    region: Optional[dict] = None,
) -> Result:
    """Register from ``start`` (a pose, or "global": no start pose, the global search over
    ``region``, the case file's [start.region] keys, by default the default region;
    "multistart": the baseline); ``method`` None (defaults), an optimiser's name
    or the case file's [method] keys. ``progress(event)`` gets a dict per level and iteration;
    an exception it raises stops the registration and is raised, as ``KeyboardInterrupt``
    (Ctrl-C) is, within one batch of DRRs."""

def load_case(path: _Path) -> Case: ...
def register_case(case: Union[_Path, Case], progress: Optional[Callable[[dict], Any]] = None) -> Result: ...
