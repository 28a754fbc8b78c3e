"""The stibvs log: one ros2-profile MCAP file per run (see ``docs/log-format.md``)."""

from replay.log.reader import LoggedStep, LogReader, decode_image, open_log
from replay.log.writer import LogWriter

__all__ = ["LogReader", "LogWriter", "LoggedStep", "decode_image", "open_log"]
