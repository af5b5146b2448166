"""FeatureBooster from Python: the C++ engine of featurebooster (colmap_boost), no PyTorch.

    import featurebooster as fb
    booster = fb.Booster.load("ORB+Boost-B")
    bits = booster.boost_keypoints(keypoints, descriptors, (width, height))
    matches, distances = fb.match(bits1, bits2, **booster.config["match"])
"""

from ._featurebooster import (
    Booster,
    Error,
    boost_database,
    cpu_isa,
    match,
    match_database,
    restore_database,
)

__all__ = [
    "Booster",
    "Error",
    "boost_database",
    "cpu_isa",
    "match",
    "match_database",
    "restore_database",
]
