# Type hints for the extension featurebooster._featurebooster (see its docstrings).
from typing import Any, Callable, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

class Error(RuntimeError):
    """A library error: bad input, files or configurations (the C++ message)."""

ProgressCallback = Callable[[int, int], None]

class Booster:
    @staticmethod
    def load(
        model: str,
        config: Optional[str] = None,
        backend: str = "fast",
        num_threads: int = 1,
    ) -> "Booster": ...
    @property
    def config(self) -> dict[str, Any]: ...
    @property
    def engine(self) -> str: ...
    def boost(
        self, geometry: npt.NDArray[np.float32], descriptors: npt.NDArray[np.float32]
    ) -> npt.NDArray[np.float32]: ...
    def boost_binary(
        self, geometry: npt.NDArray[np.float32], descriptors: npt.NDArray[np.float32]
    ) -> npt.NDArray[np.uint8]: ...
    def boost_keypoints(
        self,
        keypoints: Union[Sequence[Any], npt.NDArray[np.float32]],
        descriptors: Union[npt.NDArray[np.uint8], npt.NDArray[np.float32]],
        image_size: Tuple[int, int],
    ) -> Union[npt.NDArray[np.uint8], npt.NDArray[np.float32]]: ...

def cpu_isa() -> str: ...
def match(
    desc1: Union[npt.NDArray[np.float32], npt.NDArray[np.uint8]],
    desc2: Union[npt.NDArray[np.float32], npt.NDArray[np.uint8]],
    max_ratio: Optional[float] = None,
    max_distance: Optional[float] = None,
    cross_check: bool = True,
    float_product: str = "exact",
) -> Tuple[npt.NDArray[np.int32], npt.NDArray[np.float64]]: ...
def boost_database(
    database_path: str,
    model: str,
    output_database_path: Optional[str] = None,
    config: Optional[str] = None,
    num_threads: int = 0,
    backend: str = "fast",
    progress: Optional[ProgressCallback] = None,
) -> dict[str, Any]: ...
def restore_database(database_path: str) -> int: ...
def match_database(
    database_path: str,
    match_type: str = "exhaustive",
    match_list_path: Optional[str] = None,
    max_ratio: Optional[float] = None,
    max_distance: Optional[float] = None,
    cross_check: bool = True,
    raw_feature: str = "sift",
    num_threads: int = 0,
    progress: Optional[ProgressCallback] = None,
    float_product: str = "exact",
) -> dict[str, Any]: ...
