"""ArUco marker textures for the simulated cubes' top faces (``cubes.aruco_markers``).

Each texture is made at first use with OpenCV's ``cv2.aruco.generateImageMarker`` and written
to the model cache (nothing is downloaded or committed): the whole face, white, with the
marker's black square of ``marker_size`` in its middle, as a printed label on a real cube.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from mirage_drake.models.asset_cache import cache_root

PIXELS_PER_CELL = 32  # Texture pixels per marker cell: far more than a camera resolves.


def ArucoMarkerTexture(dictionary: str, marker_id: int, face_size: float,
                       marker_size: float) -> Path:
    """The PNG of one face (``face_size`` m square) with marker ``marker_id`` of
    ``dictionary`` (``marker_size`` m, its black square) centred on white."""
    cv_dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    # A whole number of pixels per cell; the face's pixels follow (the marker's printed size
    # is then exact to half a texture pixel, under 0.1 mm on a 5 cm face).
    side = (cv_dictionary.markerSize + 2) * PIXELS_PER_CELL
    pixels = int(round(side * face_size / marker_size))
    folder = cache_root() / "aruco"
    path = folder / f"{dictionary}_{marker_id}_{side}_{pixels}_dpi.png"
    if path.is_file():
        return path
    marker = cv2.aruco.generateImageMarker(cv_dictionary, int(marker_id), side, borderBits=1)
    face = np.full((pixels, pixels), 255, np.uint8)
    start = (pixels - side) // 2
    face[start:start + side, start:start + side] = marker
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=path.stem, suffix=".png")
    os.close(fd)
    try:  # Written, then renamed: two processes making it at once never see half a file.
        # The print resolution in the file: printed at 100 %, the face is face_size wide.
        dpi = pixels / (face_size / 0.0254)
        Image.fromarray(face).save(tmp, format="PNG", dpi=(dpi, dpi))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
