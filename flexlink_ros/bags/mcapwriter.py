"""A lean, crash-safe MCAP writer: chunked, indexed, CRC-protected.

Why not ``mcap.writer.Writer``: it builds every message record through several Python method
calls (~7.5 us per message); profiled in the recorder under a 1 kHz lockstep graph, that was
two thirds of the recorder's CPU time, enough to fall behind on two shared cores. Here a
message costs one ``struct.pack`` and two ``bytearray`` appends (~1.5 us). The file layout is
what the mcap library writes (and rosbag2's MCAP plugin): a Header; zstd (or lz4 / no) chunks
with an uncompressed-data CRC holding the Schema and Channel records before the messages that
use them, each chunk followed by its MessageIndex records; Metadata and Attachment
records; DataEnd with the data-section CRC; a summary (schemas, channels, statistics, chunk,
attachment and metadata indexes, summary offsets) and the Footer with the summary CRC.
The tests read every file back with the mcap library, mcap_ros2 and rosbags.

Record layouts: MCAP specification, https://mcap.dev/spec.
"""
from __future__ import annotations

import struct
import zlib
from typing import BinaryIO

from ..errors import BagError
from .mcapio import (MAGIC, OP_ATTACHMENT, OP_ATTACHMENT_INDEX, OP_CHANNEL, OP_CHUNK,
                     OP_CHUNK_INDEX, OP_DATA_END, OP_FOOTER, OP_HEADER, OP_MESSAGE,
                     OP_MESSAGE_INDEX, OP_METADATA, OP_METADATA_INDEX, OP_SCHEMA,
                     OP_STATISTICS, OP_SUMMARY_OFFSET)

_MESSAGE = struct.Struct("<BQHIQQ")   # opcode, length, channel, sequence, log, publish time
_RECORD = struct.Struct("<BQ")


def _str(s: str) -> bytes:
    b = s.encode()
    return struct.pack("<I", len(b)) + b


def _map(d: dict) -> bytes:
    body = b"".join(_str(str(k)) + _str(str(v)) for k, v in d.items())
    return struct.pack("<I", len(body)) + body


def _record(op: int, body: bytes) -> bytes:
    return _RECORD.pack(op, len(body)) + body


class McapWriter:
    """Write one MCAP file to a binary stream opened for writing.

    Parameters
    ----------
    stream : binary file
        Written sequentially; ``flush()`` flushes it.
    chunk_size : int
        Uncompressed bytes of message records per chunk before it is written.
    compression : {'zstd', 'lz4', ''}
    """

    def __init__(self, stream: BinaryIO, *, chunk_size: int = 1 << 20,
                 compression: str = "zstd"):
        if compression == "zstd":
            import zstandard
            self._compress = zstandard.ZstdCompressor().compress
        elif compression == "lz4":
            import lz4.frame
            self._compress = lz4.frame.compress
        elif compression in ("", "none"):
            compression, self._compress = "", None
        else:
            raise BagError(f"unknown MCAP chunk compression {compression!r}")
        self._f = stream
        self._compression = compression
        self.chunk_size = int(chunk_size)
        self._pos = 0
        self._crc = 0
        self._schemas: list[bytes] = []       # records, repeated in the summary
        self._channels: list[bytes] = []
        self._channel_ids: set[int] = set()
        self._chunk = bytearray()
        self._index: dict[int, list] = {}     # channel -> [log_time, offset, log_time, ...]
        self._chunk_indexes: list[bytes] = []
        self._attachment_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self.channel_counts: dict[int, int] = {}
        self.message_count = 0
        self.start_time: int | None = None
        self.end_time: int | None = None
        self._finished = False

    # -- low level ----------------------------------------------------------------------------
    def _write(self, data: bytes) -> None:
        self._f.write(data)
        self._crc = zlib.crc32(data, self._crc)
        self._pos += len(data)

    def start(self, profile: str, library: str) -> None:
        self._write(MAGIC)
        self._write(_record(OP_HEADER, _str(profile) + _str(library)))

    # -- definitions --------------------------------------------------------------------------
    def register_schema(self, schema_id: int, name: str, encoding: str, data: bytes) -> None:
        rec = _record(OP_SCHEMA, struct.pack("<H", schema_id) + _str(name) + _str(encoding)
                      + struct.pack("<I", len(data)) + data)
        self._schemas.append(rec)
        self._chunk += rec  # inside the next chunk: CRC-protected, and before its messages

    def register_channel(self, channel_id: int, schema_id: int, topic: str, encoding: str,
                         metadata: dict) -> None:
        if channel_id in self._channel_ids:
            raise BagError(f"MCAP channel id {channel_id} registered twice")
        rec = _record(OP_CHANNEL, struct.pack("<HH", channel_id, schema_id) + _str(topic)
                      + _str(encoding) + _map(metadata))
        self._channels.append(rec)
        self._channel_ids.add(channel_id)
        self.channel_counts[channel_id] = 0
        self._chunk += rec

    def add_metadata(self, name: str, values: dict) -> None:
        self._flush_chunk()
        rec = _record(OP_METADATA, _str(name) + _map(values))
        self._metadata_indexes.append(_record(OP_METADATA_INDEX, struct.pack(
            "<QQ", self._pos, len(rec)) + _str(name)))
        self._write(rec)

    def add_attachment(self, name: str, media_type: str, data: bytes, log_time: int = 0,
                       create_time: int = 0) -> None:
        self._flush_chunk()
        body = struct.pack("<QQ", log_time, create_time) + _str(name) + _str(media_type) + \
            struct.pack("<Q", len(data)) + data
        body += struct.pack("<I", zlib.crc32(body))
        rec = _record(OP_ATTACHMENT, body)
        self._attachment_indexes.append(_record(OP_ATTACHMENT_INDEX, struct.pack(
            "<QQQQQ", self._pos, len(rec), log_time, create_time, len(data)) + _str(name)
            + _str(media_type)))
        self._write(rec)

    # -- messages -----------------------------------------------------------------------------
    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        """Append one message to the open chunk (the hot path: keep it short)."""
        buf = self._chunk
        idx = self._index.get(channel_id)
        if idx is None:
            if channel_id not in self._channel_ids:
                raise BagError(f"MCAP message on unregistered channel {channel_id}")
            idx = self._index[channel_id] = []
        idx.append(log_time)
        idx.append(len(buf))
        buf += _MESSAGE.pack(OP_MESSAGE, 22 + len(data), channel_id, sequence, log_time,
                             publish_time)
        buf += data
        if len(buf) >= self.chunk_size:
            self._flush_chunk()

    def _flush_chunk(self) -> None:
        """Write the open chunk and its message indexes (nothing until it holds a message:
        schemas and channels wait in it; the summary repeats them in any case)."""
        if not self._index:
            return
        raw = bytes(self._chunk)
        self._chunk = bytearray()
        index, self._index = self._index, {}
        lo, hi, n = None, None, 0
        for cid, entries in index.items():
            times = entries[0::2]
            tmin, tmax = min(times), max(times)
            lo = tmin if lo is None or tmin < lo else lo
            hi = tmax if hi is None or tmax > hi else hi
            self.channel_counts[cid] += len(times)
            n += len(times)
        stored = self._compress(raw) if self._compress else raw
        chunk_start = self._pos
        rec = _record(OP_CHUNK, struct.pack("<QQQI", lo, hi, len(raw), zlib.crc32(raw))
                      + _str(self._compression) + struct.pack("<Q", len(stored)) + stored)
        self._write(rec)
        offsets, idx_bytes = {}, []
        pos = self._pos
        for cid, entries in index.items():
            pairs = struct.pack(f"<{len(entries)}Q", *entries)
            body = struct.pack("<HI", cid, len(pairs)) + pairs
            r = _record(OP_MESSAGE_INDEX, body)
            offsets[cid] = pos
            pos += len(r)
            idx_bytes.append(r)
        idx_data = b"".join(idx_bytes)
        self._write(idx_data)
        offs = b"".join(struct.pack("<HQ", c, o) for c, o in offsets.items())
        self._chunk_indexes.append(_record(OP_CHUNK_INDEX, struct.pack(
            "<QQQQ", lo, hi, chunk_start, len(rec)) + struct.pack("<I", len(offs)) + offs
            + struct.pack("<Q", len(idx_data)) + _str(self._compression)
            + struct.pack("<QQ", len(stored), len(raw))))
        self.message_count += n
        self.start_time = lo if self.start_time is None else min(self.start_time, lo)
        self.end_time = hi if self.end_time is None else max(self.end_time, hi)

    @property
    def pending_messages(self) -> int:
        return sum(len(v) for v in self._index.values()) // 2

    def counts(self) -> dict[int, int]:
        """Messages per channel, including those in the open chunk."""
        out = dict(self.channel_counts)
        for cid, entries in self._index.items():
            out[cid] += len(entries) // 2
        return out

    def time_range(self) -> tuple[int | None, int | None]:
        lo, hi = self.start_time, self.end_time
        for entries in self._index.values():
            times = entries[0::2]
            lo = min(times) if lo is None else min(lo, min(times))
            hi = max(times) if hi is None else max(hi, max(times))
        return lo, hi

    def flush(self) -> None:
        """Write the open chunk and flush the stream (a killed writer keeps all of it)."""
        self._flush_chunk()
        self._f.flush()

    # -- end ----------------------------------------------------------------------------------
    def finish(self) -> None:
        """DataEnd, summary, footer and closing magic; the stream stays open."""
        if self._finished:
            return
        self._flush_chunk()
        self._write(_record(OP_DATA_END, struct.pack("<I", self._crc)))
        summary_start = self._pos
        groups = []
        parts = []
        pos = summary_start

        def group(op: int, records: list[bytes]) -> None:
            nonlocal pos
            if not records:
                return
            data = b"".join(records)
            groups.append((op, pos, len(data)))
            parts.append(data)
            pos += len(data)

        counts = self.counts()
        stats = struct.pack("<QHIIIIQQ", self.message_count, len(self._schemas),
                            len(self._channels), len(self._attachment_indexes),
                            len(self._metadata_indexes), len(self._chunk_indexes),
                            self.start_time or 0, self.end_time or 0)
        cmap = b"".join(struct.pack("<HQ", c, n) for c, n in sorted(counts.items()))
        stats += struct.pack("<I", len(cmap)) + cmap
        group(OP_SCHEMA, self._schemas)
        group(OP_CHANNEL, self._channels)
        group(OP_STATISTICS, [_record(OP_STATISTICS, stats)])
        group(OP_CHUNK_INDEX, self._chunk_indexes)
        group(OP_ATTACHMENT_INDEX, self._attachment_indexes)
        group(OP_METADATA_INDEX, self._metadata_indexes)
        offsets_start = pos
        offsets = b"".join(_record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", op, start, length))
                           for op, start, length in groups)
        summary = b"".join(parts) + offsets
        footer_head = _RECORD.pack(OP_FOOTER, 20) + struct.pack("<QQ", summary_start,
                                                                offsets_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._f.write(summary + footer_head + struct.pack("<I", crc) + MAGIC)
        self._finished = True
