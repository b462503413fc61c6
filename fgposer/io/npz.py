"""``.npz`` files that are the same bytes for the same arrays.

``numpy.savez_compressed`` stamps every member with the time it was written, so two runs that
compute identical arrays write different files. Here each member gets a fixed timestamp (the
zip format's earliest, 1980-01-01) and the members keep the order given: the same inputs and
method give a byte-identical ``poses.npz`` on a rerun, which a user can check with a hash.
``numpy.load`` reads these files as any other.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Mapping

import numpy as np

_EPOCH = (1980, 1, 1, 0, 0, 0)


def save_npz(path: str | os.PathLike, arrays: Mapping[str, np.ndarray],
             compress: bool = True) -> None:
    """Write ``arrays`` (name -> array, no object arrays) to ``path`` as an npz archive, each
    member ``name.npy``, deflated unless ``compress`` is False, with fixed timestamps."""
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(path, "w", compression=method, allowZip64=True) as zf:
        for name, value in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_EPOCH)
            info.compress_type = method
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(value), allow_pickle=False)


__all__ = ["save_npz"]
