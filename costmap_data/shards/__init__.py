"""Versioned HDF5 shards: layout constants, writers, reader, JSON-Schema validation.

Importing this package does not import h5py; the writer and reader modules do.
See :mod:`costmap_data.shards.layout` for the root attributes every shard carries.
"""

from costmap_data.shards.layout import FRAMES, POSES, SCHEMAS, SERIES, SHARD, TRUTH

__all__ = ["FRAMES", "POSES", "SCHEMAS", "SERIES", "SHARD", "TRUTH"]
