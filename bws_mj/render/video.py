"""Returns the MP4 writer of ``bws render``: H.264 through PyAV, playable in browsers.

libx264, yuv420p, no B-frames and ``+faststart`` (the index before the data) make a file
that browsers play while it loads; the encoded frames also come back as Annex-B bytes with
SPS/PPS before each key frame, the form foxglove.CompressedVideo wants in MCAP.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any, Self

import numpy as np

#: Key frame interval of the video [s of video] (seeking in players and Foxglove).
KEYFRAME_INTERVAL_S = 2.0
#: libx264's constant rate factor: its range (0 lossless, 51 worst) and its own default.
CRF_MIN, CRF_MAX, DEFAULT_CRF = 0, 51, 23
#: libx264 preset: a fast one, as every frame is encoded next to its (software GL) drawing.
DEFAULT_PRESET = "veryfast"


@dataclass
class EncodedFrame:
    """Returns one encoded video frame: index, Annex-B H.264 bytes, key frame or not."""

    index: int
    data: bytes
    keyframe: bool


class Mp4Writer:
    """Returns an H.264 MP4 writer (PyAV, libx264, yuv420p, no B-frames, +faststart).

    :meth:`write` takes frames (H, W, 3) uint8 RGB in order and returns the frames the
    encoder has finished, as Annex-B bytes with SPS/PPS in front of every key frame (the
    form foxglove.CompressedVideo wants). Use as a context manager: leaving it flushes the
    encoder and closes the file, which is then playable whatever happened.
    """

    def __init__(
        self,
        path: Path,
        width: int,
        height: int,
        rate: Fraction,
        *,
        crf: int = DEFAULT_CRF,
        preset: str = DEFAULT_PRESET,
        keyframe_interval_s: float = KEYFRAME_INTERVAL_S,
    ) -> None:
        # Here, not at the top: PyAV: optional, only for encoding a video.
        import av

        self.path = Path(path)
        self.container = av.open(str(self.path), mode="w", options={"movflags": "+faststart"})
        self.stream = self.container.add_stream("libx264", rate=rate)
        self.stream.width, self.stream.height = width, height
        self.stream.pix_fmt = "yuv420p"
        cc = self.stream.codec_context
        cc.max_b_frames = 0
        cc.gop_size = max(1, round(float(rate) * keyframe_interval_s))
        self.stream.options = {"crf": str(crf), "preset": preset, "bf": "0"}
        self.frames_written = 0
        self._headers: bytes | None = None
        self._closed = False

    def write(self, rgb: np.ndarray) -> list[EncodedFrame]:
        """Encodes one frame; returns the frames the encoder has completed so far."""
        # Here, not at the top: PyAV: optional, only for encoding a video.
        import av

        frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
        frame.pts = self.frames_written
        self.frames_written += 1
        return self._mux(self.stream.encode(frame))

    def close(self) -> list[EncodedFrame]:
        """Flushes the encoder and closes the file; returns the last frames (idempotent)."""
        if self._closed:
            return []
        self._closed = True
        try:
            out = self._mux(self.stream.encode(None))
        finally:
            self.container.close()
        return out

    def _mux(self, packets: Sequence[Any]) -> list[EncodedFrame]:
        out = []
        for p in packets:
            data = bytes(p)
            if p.is_keyframe:
                if self._headers is None:
                    ed = self.stream.codec_context.extradata or b""
                    self._headers = ed if ed[:3] == b"\0\0\1" or ed[:4] == b"\0\0\0\1" else b""
                data = self._headers + data
            out.append(EncodedFrame(int(p.pts), data, bool(p.is_keyframe)))
            self.container.mux(p)
        return out

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
