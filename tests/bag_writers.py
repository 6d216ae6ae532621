"""ROS 1 / ROS 2 bags written with rosbags' own writers and typestores, for the importer tests."""

from rosbags.typesys import Stores, get_typestore


def bag_writer(path, ros, storage="sqlite3", compression=None):
    """``(writer, typestore, serialize)`` for a ROS 1 ``.bag`` (``compression`` "bz2" / "lz4"
    chunks) or a ROS 2 bag folder of ``storage`` sqlite3 / mcap (``compression`` "file" /
    "message": zstd per file or per message)."""
    if ros == 1:
        from rosbags.rosbag1 import Writer

        store = get_typestore(Stores.ROS1_NOETIC)
        writer = Writer(path)
        if compression:
            writer.set_compression(Writer.CompressionFormat[compression.upper()])
        return writer, store, store.serialize_ros1
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    store = get_typestore(Stores.ROS2_HUMBLE)
    writer = Writer(path, version=9, storage_plugin=StoragePlugin[storage.upper()])
    if compression:
        writer.set_compression(CompressionMode[compression.upper()], CompressionFormat.ZSTD)
    return writer, store, store.serialize_cdr


def header(store, ros, t_sec, frame="camera"):
    """A ``std_msgs/Header`` stamped ``t_sec`` (``seq`` only in ROS 1)."""
    T = store.types
    sec, nsec = divmod(int(round(t_sec * 1e9)), 10**9)
    stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
    extra = {"seq": 0} if ros == 1 else {}
    return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame, **extra)
