"""rosbag2 bags in MCAP storage, written, read and recovered without ROS.

- :class:`BagWriter` / :class:`BackgroundWriter`: write a bag (``metadata.yaml`` +
  ``<name>_N.mcap``), chunked so that a killed recorder loses at most its open chunk.
- :func:`recover_bag`: make a killed recording readable again, with true counts.
- :func:`bag_info`, :func:`iter_messages`: inspect and read a bag.
"""

from dcreact_ros.bag.metadata import FileRecord, MetadataError, TopicRecord, qos_profile
from dcreact_ros.bag.reader import BagFileInfo, BagInfo, BagMessage, bag_info, iter_messages
from dcreact_ros.bag.recover import FileRecovery, RecoveryError, RecoveryReport, TopicRecovery, recover_bag
from dcreact_ros.bag.schemas import (
    MessageDefinition,
    UnknownMessageTypeError,
    message_definition,
    type_description_hash,
)
from dcreact_ros.bag.writer import (
    BackgroundWriter,
    BagClosedError,
    BagError,
    BagExistsError,
    BagSummary,
    BagWriteError,
    BagWriter,
)

__all__ = [
    "BackgroundWriter",
    "BagClosedError",
    "BagError",
    "BagExistsError",
    "BagFileInfo",
    "BagInfo",
    "BagMessage",
    "BagSummary",
    "BagWriteError",
    "BagWriter",
    "FileRecord",
    "FileRecovery",
    "MessageDefinition",
    "MetadataError",
    "RecoveryError",
    "RecoveryReport",
    "TopicRecord",
    "TopicRecovery",
    "UnknownMessageTypeError",
    "bag_info",
    "iter_messages",
    "message_definition",
    "qos_profile",
    "recover_bag",
    "type_description_hash",
]
