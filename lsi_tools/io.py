"""Public short name of ``lsi_tools.core.io``: the one checked reader and writer of a dataset folder."""

from lsi_tools.core.atomic import atomic_dir, atomic_file
from lsi_tools.core.io import (
    FRAMES,
    MANIFEST,
    SPLITS,
    Dataset,
    ImageTransfer,
    read_dataset,
    read_split,
    split_path,
    write_dataset,
    write_split,
)

__all__ = ["FRAMES", "MANIFEST", "SPLITS", "Dataset", "ImageTransfer", "atomic_dir", "atomic_file",
           "read_dataset", "read_split", "split_path", "write_dataset", "write_split"]
