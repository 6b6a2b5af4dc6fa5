"""Extract's IMU messages held per topic and parsed in blocks (one numpy pass) into their series collectors."""

from __future__ import annotations

from typing import Any

IMU_TYPE = "sensor_msgs/msg/Imu"
"""The message type parsed in blocks."""

IMU_BLOCK = 4096
"""IMU messages of a topic parsed at once (:func:`~costmap_data.bags.series.imu_block`)."""


class ImuQueue:
    """Imu messages of each series topic, held and parsed in blocks (one numpy pass instead of per-message
    Python); a block whose messages differ in size or layout goes message by message, as extract's reader loop did:
    :func:`~costmap_data.bags.series.imu_payload`, else rosbags' decoder, else counted undecodable."""

    def __init__(self, reader: Any, collectors: dict[str, Any], tally: Any,
                 decode_errors: tuple[type[BaseException], ...]) -> None:
        self.reader, self.collectors, self.tally, self.decode_errors = reader, collectors, tally, decode_errors
        self.pending: dict[str, tuple[list[Any], list[int]]] = {}

    def add(self, msg: Any) -> None:
        datas, logs = self.pending.setdefault(msg.topic, ([], []))
        datas.append(msg.data)
        logs.append(msg.log_time_ns)
        if len(datas) >= IMU_BLOCK:
            self.flush(msg.topic)

    def flush(self, topic: str | None = None) -> None:
        """Parse the held messages of ``topic`` (of every topic when None) into their collectors."""
        import numpy as np

        from costmap_data.bags.series import imu_block

        for name in [topic] if topic is not None else list(self.pending):
            datas, logs = self.pending.pop(name, ([], []))
            if not datas:
                continue
            try:
                header_ns, frame_id, payload = imu_block(datas, self.reader.is_ros1)
            except ValueError:
                self._one_by_one(name, datas, logs)
                continue
            self.collectors[name].add_packed_block(header_ns, frame_id, payload, np.asarray(logs, np.int64))

    def _one_by_one(self, topic: str, datas: list[Any], logs: list[int]) -> None:
        from costmap_data.bags.series import imu_payload

        col = self.collectors[topic]
        for data, log_ns in zip(datas, logs, strict=True):
            try:
                imu = imu_payload(data, self.reader.is_ros1)
            except ValueError:
                pass
            else:
                col.add_packed(imu[2], imu[0], imu[1], log_ns)
                continue
            try:
                col.add(self.reader.deserialize(data, IMU_TYPE), log_ns)
            except self.decode_errors as err:
                self.tally.undecodable[topic] += 1
                self.tally.first_error.setdefault(topic, f"{type(err).__name__}: {err}")
