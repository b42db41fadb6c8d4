"""ROS image messages to image files: sensor_msgs/Image (raw pixels) to PNG, sensor_msgs/CompressedImage kept as
the bytes it carries (PNG or JPEG, not re-encoded).

Raw encodings (the names of ROS's sensor_msgs/image_encodings.h): ``mono8`` / ``8UC1``, ``mono16`` / ``16UC1``
(written as a 16-bit PNG), ``bgr8`` / ``8UC3``, ``rgb8``, ``bgra8``, ``rgba8``, and the 8-bit Bayer patterns
``bayer_rggb8`` ``bayer_bggr8`` ``bayer_gbrg8`` ``bayer_grbg8`` (demosaiced to colour as cv_bridge does). Any
other encoding (float images, depth, YUV, 16-bit colour) is refused by name.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgcal.errors import DatasetError

#: encoding -> (channels, numpy dtype of one channel)
_RAW = {"mono8": (1, np.uint8), "8UC1": (1, np.uint8), "mono16": (1, np.uint16), "16UC1": (1, np.uint16),
        "bgr8": (3, np.uint8), "8UC3": (3, np.uint8), "rgb8": (3, np.uint8), "bgra8": (4, np.uint8),
        "rgba8": (4, np.uint8), "bayer_rggb8": (1, np.uint8), "bayer_bggr8": (1, np.uint8),
        "bayer_gbrg8": (1, np.uint8), "bayer_grbg8": (1, np.uint8)}
ENCODINGS = tuple(_RAW)
#: cv_bridge's Bayer table (OpenCV names the pattern by the second row's first two pixels)
_BAYER = {"bayer_rggb8": "COLOR_BayerBG2BGR", "bayer_bggr8": "COLOR_BayerRG2BGR",
          "bayer_gbrg8": "COLOR_BayerGR2BGR", "bayer_grbg8": "COLOR_BayerGB2BGR"}
_COLOUR = {"rgb8": "COLOR_RGB2BGR", "bgra8": "COLOR_BGRA2BGR", "rgba8": "COLOR_RGBA2BGR"}


@dataclass(frozen=True)
class ImageFile:
    """An image ready to be written: file ``suffix`` (``.png`` / ``.jpg``), its bytes, and its size [px]."""

    suffix: str
    data: bytes
    width: int
    height: int


def raw_image_file(msg: object, where: str) -> ImageFile:
    """A sensor_msgs/Image message as a PNG file (``where`` names the message in errors)."""
    import cv2

    enc = str(msg.encoding)
    if enc not in _RAW:
        raise DatasetError(f"{where}: image encoding {enc!r} is not supported; supported: {', '.join(ENCODINGS)}")
    channels, dtype = _RAW[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    itemsize = np.dtype(dtype).itemsize
    data = np.asarray(msg.data, np.uint8)
    if h <= 0 or w <= 0 or step < w * channels * itemsize or data.size < h * step:
        raise DatasetError(f"{where}: image {w}x{h} {enc} with step {step} holds {data.size} bytes: inconsistent "
                           f"(needs step >= {w * channels * itemsize} and {h} rows of step bytes)")
    rows = data[:h * step].reshape(h, step)[:, :w * channels * itemsize]
    px = np.ascontiguousarray(rows).view(np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<"))
    img = px.astype(dtype).reshape((h, w, channels) if channels > 1 else (h, w))
    if enc in _BAYER:
        img = cv2.cvtColor(img, getattr(cv2, _BAYER[enc]))
    elif enc in _COLOUR:
        img = cv2.cvtColor(img, getattr(cv2, _COLOUR[enc]))
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise DatasetError(f"{where}: the {w}x{h} {enc} image could not be encoded as PNG")
    return ImageFile(".png", buf.tobytes(), w, h)


def compressed_image_file(msg: object, where: str) -> ImageFile:
    """A sensor_msgs/CompressedImage (PNG or JPEG) as its own bytes, checked to decode."""
    import cv2

    data = bytes(np.asarray(msg.data, np.uint8))
    fmt = str(msg.format)
    if "compresseddepth" in fmt.lower().replace(" ", ""):
        raise DatasetError(f"{where}: compressedDepth images ({fmt!r}) are depth maps, not camera images")
    if data.startswith(b"\x89PNG\r\n\x1a\n"):
        suffix = ".png"
    elif data.startswith(b"\xff\xd8"):
        suffix = ".jpg"
    else:
        raise DatasetError(f"{where}: compressed image (format {fmt!r}) is neither PNG nor JPEG "
                           f"(first bytes {data[:8]!r})")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DatasetError(f"{where}: compressed {suffix[1:].upper()} image (format {fmt!r}) cannot be decoded")
    return ImageFile(suffix, data, int(img.shape[1]), int(img.shape[0]))
