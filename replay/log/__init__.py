"""The stibvs log: one ros2-profile MCAP file per run (see ``docs/log-format.md``)."""

from replay.log.image import ImageError, message_array, to_array
from replay.log.reader import LoggedStep, LogReader, decode_image, open_log
from replay.log.writer import LogWriter

__all__ = ["ImageError", "LogReader", "LogWriter", "LoggedStep", "decode_image",
           "message_array", "open_log", "to_array"]
