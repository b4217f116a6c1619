"""Writes every run to an MCAP file that Foxglove opens, and reads such files back.

Modules, each one thing:

- :mod:`bws_mj.mcap.schemas`: topics, the channel table, JSON Schemas, field docs;
- :mod:`bws_mj.mcap.encoding`: times, timestamps and values as JSON;
- :mod:`bws_mj.mcap.provenance`: metadata records (version, git commit, command line,
  parameters, scenario, how the run ended);
- :mod:`bws_mj.mcap.writer`: :class:`RunLogger`, the writer of a run (public mcap API,
  log-time order); its parts: :mod:`bws_mj.mcap.stream` (the file in log-time order),
  :mod:`bws_mj.mcap.series` (the columns a run logs and their channels),
  :mod:`bws_mj.mcap.row_batch` (a batch's records, other messages merged after their
  rows), :mod:`bws_mj.mcap.scene_stream` (the 3D scene's part of the file),
  :mod:`bws_mj.mcap.attachments` (layout, parameters, MJCF); :mod:`bws_mj.mcap.events`:
  its events and running metrics;
- :mod:`bws_mj.mcap.scene3d`: the device in 3D (foxglove.SceneUpdate, FrameTransforms,
  CameraCalibration) from the compiled MuJoCo scene model; :mod:`bws_mj.mcap.scene_instants`
  its messages of many instants at once, :mod:`bws_mj.mcap.scene_entities` their pieces;
- :mod:`bws_mj.mcap.reader`: :func:`read_info`, :func:`iter_messages`,
  :func:`read_timeseries`, recovery of truncated files.

This package is ``bws_mj.mcap``; the third-party library stays ``mcap`` (absolute imports).
"""

from bws_mj.mcap.attachments import LAYOUT_NAME, layout_text
from bws_mj.mcap.encoding import time_ns
from bws_mj.mcap.provenance import git_commit
from bws_mj.mcap.reader import (
    MCAP_MAGIC,
    ChannelInfo,
    McapInfo,
    McapTimeseries,
    iter_messages,
    read_info,
    read_timeseries,
)
from bws_mj.mcap.schemas import (
    ALL_SERIES_CHANNELS,
    CAMERA_CALIBRATION_SCHEMA,
    COMPRESSED_VIDEO_SCHEMA,
    FRAME_TRANSFORMS_SCHEMA,
    MESSAGE_ENCODING,
    METRICS_SCHEMA,
    PLANT_CHANNELS,
    SCENE_UPDATE_SCHEMA,
    SCHEMA_ENCODING,
    SERIES_CHANNELS,
    SERIES_TOPICS,
    TOPIC_CAMERA_INFO,
    TOPIC_CONTROL,
    TOPIC_ERRORS,
    TOPIC_ESTIMATES,
    TOPIC_EVENTS,
    TOPIC_METRICS,
    TOPIC_REFERENCE,
    TOPIC_ROPE,
    TOPIC_RUNNING,
    TOPIC_SCENE,
    TOPIC_STATE,
    TOPIC_TENDONS,
    TOPIC_TRANSFORMS,
    TOPIC_VIDEO,
    SeriesChannel,
    channels_for,
    foxglove_schema,
    logged_columns,
)
from bws_mj.mcap.writer import CHUNK_SIZE_BYTES, VIZ_RATE_HZ, RunLogger

__all__ = [
    "ALL_SERIES_CHANNELS",
    "CAMERA_CALIBRATION_SCHEMA",
    "CHUNK_SIZE_BYTES",
    "COMPRESSED_VIDEO_SCHEMA",
    "FRAME_TRANSFORMS_SCHEMA",
    "LAYOUT_NAME",
    "MCAP_MAGIC",
    "MESSAGE_ENCODING",
    "METRICS_SCHEMA",
    "PLANT_CHANNELS",
    "SCENE_UPDATE_SCHEMA",
    "SCHEMA_ENCODING",
    "SERIES_CHANNELS",
    "SERIES_TOPICS",
    "TOPIC_CAMERA_INFO",
    "TOPIC_CONTROL",
    "TOPIC_ERRORS",
    "TOPIC_ESTIMATES",
    "TOPIC_EVENTS",
    "TOPIC_METRICS",
    "TOPIC_REFERENCE",
    "TOPIC_ROPE",
    "TOPIC_RUNNING",
    "TOPIC_SCENE",
    "TOPIC_STATE",
    "TOPIC_TENDONS",
    "TOPIC_TRANSFORMS",
    "TOPIC_VIDEO",
    "VIZ_RATE_HZ",
    "ChannelInfo",
    "McapInfo",
    "McapTimeseries",
    "RunLogger",
    "SeriesChannel",
    "channels_for",
    "foxglove_schema",
    "git_commit",
    "iter_messages",
    "layout_text",
    "logged_columns",
    "read_info",
    "read_timeseries",
    "time_ns",
]
