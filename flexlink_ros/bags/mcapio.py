"""A checking MCAP record scanner: every byte of a bag file is accounted for or reported.

The scanner walks the data section record by record (it does not trust the summary), checks
each chunk's CRC, the data-section CRC in DataEnd and the summary CRC in the footer, and stops
at the first problem. In strict mode that problem is a :class:`BagError` naming the file, the
byte offset and what is wrong; in recovery mode (used by ``flexlink bag repair``) the scan keeps
everything before it: whole chunks only, so a chunk cut off by a killed recorder is dropped as
a unit.

Record layout: MCAP specification, https://mcap.dev/spec (opcode u8, length u64, body).
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import BagError

MAGIC = b"\x89MCAP0\r\n"

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_ATTACHMENT = 0x09
OP_ATTACHMENT_INDEX = 0x0A
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F

OPCODE_NAMES = {OP_HEADER: "Header", OP_FOOTER: "Footer", OP_SCHEMA: "Schema",
                OP_CHANNEL: "Channel", OP_MESSAGE: "Message", OP_CHUNK: "Chunk",
                OP_MESSAGE_INDEX: "MessageIndex", OP_CHUNK_INDEX: "ChunkIndex",
                OP_ATTACHMENT: "Attachment", OP_ATTACHMENT_INDEX: "AttachmentIndex",
                OP_STATISTICS: "Statistics", OP_METADATA: "Metadata",
                OP_METADATA_INDEX: "MetadataIndex", OP_SUMMARY_OFFSET: "SummaryOffset",
                OP_DATA_END: "DataEnd"}
_SUMMARY_OPS = {OP_SCHEMA, OP_CHANNEL, OP_CHUNK_INDEX, OP_ATTACHMENT_INDEX, OP_STATISTICS,
                OP_METADATA_INDEX, OP_SUMMARY_OFFSET}
_FOOTER_SIZE = 1 + 8 + 20
_MAX_INFLATION = 1024  # a chunk claiming more than 1024x its compressed size is corrupt


class _Bad(Exception):
    """A malformed record; the scanner turns it into a problem at the record's offset."""


@dataclass
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict


@dataclass
class Attachment:
    name: str
    media_type: str
    data: bytes
    log_time: int = 0
    create_time: int = 0


@dataclass
class Message:
    channel_id: int
    sequence: int
    log_time: int
    publish_time: int
    data: bytes


@dataclass
class ScanResult:
    """Everything read from one MCAP file, in file order."""

    path: Path
    size: int
    profile: str = ""
    library: str = ""
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    metadata: list[tuple[str, dict]] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    chunks: int = 0
    complete: bool = False          # footer reached and every check passed
    problem: str | None = None      # first problem found, None for a sound file
    problem_kind: str | None = None  # 'truncated', 'corrupted' or 'unsupported'
    problem_offset: int | None = None
    valid_end: int = 0              # offset just after the last record kept
    # salvage (scan_mcap(salvage=True)): byte ranges [start, end) skipped over damage, chunks
    # kept after the first damage, messages dropped because their channel was in lost bytes
    skipped: list[tuple[int, int]] = field(default_factory=list)
    salvaged_chunks: int = 0
    dropped_messages: int = 0

    def metadata_dict(self, name: str) -> dict | None:
        """The last metadata record called ``name`` (as a dict), or None."""
        for rec_name, values in reversed(self.metadata):
            if rec_name == name:
                return values
        return None

    def attachment(self, name: str) -> Attachment | None:
        for att in reversed(self.attachments):
            if att.name == name:
                return att
        return None


class _Cursor:
    """Bounded little-endian reads from one record body."""

    __slots__ = ("buf", "pos", "end")

    def __init__(self, buf: memoryview, start: int, end: int):
        self.buf, self.pos, self.end = buf, start, end

    def take(self, n: int) -> memoryview:
        if n < 0 or self.pos + n > self.end:
            raise _Bad(f"field of {n} bytes runs past the end of its record")
        out = self.buf[self.pos:self.pos + n]
        self.pos += n
        return out

    def u16(self) -> int:
        return struct.unpack("<H", self.take(2))[0]

    def u32(self) -> int:
        return struct.unpack("<I", self.take(4))[0]

    def u64(self) -> int:
        return struct.unpack("<Q", self.take(8))[0]

    def string(self) -> str:
        raw = self.take(self.u32())
        try:
            return str(raw, "utf-8")
        except UnicodeDecodeError:
            raise _Bad("a string field is not valid UTF-8") from None

    def map(self) -> dict:
        length = self.u32()
        stop = self.pos + length
        if stop > self.end:
            raise _Bad("a map field runs past the end of its record")
        out = {}
        inner = _Cursor(self.buf, self.pos, stop)
        while inner.pos < stop:
            key = inner.string()
            out[key] = inner.string()
        self.pos = stop
        return out

    def rest(self) -> bytes:
        out = bytes(self.buf[self.pos:self.end])
        self.pos = self.end
        return out


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if size > _MAX_INFLATION * len(data) + (1 << 20):
        raise _Bad(f"chunk claims {size} uncompressed bytes from {len(data)}")
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard
        try:
            return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        except zstandard.ZstdError as exc:
            raise _Bad(f"zstd data does not decompress ({exc})") from None
    if compression == "lz4":
        import lz4.frame
        try:
            return lz4.frame.decompress(data)
        except RuntimeError as exc:
            raise _Bad(f"lz4 data does not decompress ({exc})") from None
    raise _Bad(f"unsupported chunk compression {compression!r}")


class _Scanner:
    def __init__(self, path: Path, data: bytes):
        self.path = path
        self.data = data
        self.buf = memoryview(data)
        self.res = ScanResult(path=path, size=len(data))
        self.lenient = False  # salvage: a message on an unknown channel is dropped, not fatal

    # -- one record ------------------------------------------------------------------------
    def _schema(self, c: _Cursor, into: dict) -> None:
        sid = c.u16()
        into[sid] = Schema(sid, c.string(), c.string(), bytes(c.take(c.u32())))

    def _channel(self, c: _Cursor, schemas: dict, into: dict) -> None:
        cid = c.u16()
        schema_id = c.u16()
        topic = c.string()
        encoding = c.string()
        meta = c.map()
        if schema_id and schema_id not in schemas:
            raise _Bad(f"channel {cid} ({topic}) refers to unknown schema {schema_id}")
        into[cid] = Channel(cid, schema_id, topic, encoding, meta)

    def _message(self, c: _Cursor, channels: dict) -> Message:
        cid = c.u16()
        seq = c.u32()
        log_time = c.u64()
        pub_time = c.u64()
        if cid not in channels:
            if self.lenient:  # its Channel record was in the damaged bytes
                self.res.dropped_messages += 1
                return None
            raise _Bad(f"message on unknown channel id {cid}")
        return Message(cid, seq, log_time, pub_time, c.rest())

    def _chunk(self, c: _Cursor):
        c.u64(), c.u64()  # message start/end time: recomputed from the messages
        size = c.u64()
        crc = c.u32()
        compression = c.string()
        stored = bytes(c.take(c.u64()))
        raw = _decompress(compression, stored, size)
        if len(raw) != size:
            raise _Bad(f"chunk decompresses to {len(raw)} bytes, its header says {size}")
        if crc and zlib.crc32(raw) != crc:
            raise _Bad("chunk fails its CRC check")
        # Parse into scratch tables; commit only if the whole chunk is sound.
        schemas = dict(self.res.schemas)
        channels = dict(self.res.channels)
        messages = []
        inner = memoryview(raw)
        pos, end = 0, len(raw)
        while pos < end:
            if pos + 9 > end:
                raise _Bad("chunk ends inside a record header")
            op = inner[pos]
            (length,) = struct.unpack_from("<Q", inner, pos + 1)
            stop = pos + 9 + length
            if stop > end:
                raise _Bad(f"record inside the chunk claims {length} bytes past its end")
            rc = _Cursor(inner, pos + 9, stop)
            if op == OP_SCHEMA:
                self._schema(rc, schemas)
            elif op == OP_CHANNEL:
                self._channel(rc, schemas, channels)
            elif op == OP_MESSAGE:
                m = self._message(rc, channels)
                if m is not None:
                    messages.append(m)
            elif op < 0x80:
                raise _Bad(f"record type 0x{op:02x} is not allowed inside a chunk")
            pos = stop
        self.res.schemas = schemas
        self.res.channels = channels
        self.res.messages.extend(messages)
        self.res.chunks += 1

    def _attachment(self, c: _Cursor, body_start: int) -> None:
        log_time = c.u64()
        create_time = c.u64()
        name = c.string()
        media_type = c.string()
        data = bytes(c.take(c.u64()))
        crc_end = c.pos
        crc = c.u32()
        if crc and zlib.crc32(self.buf[body_start:crc_end]) != crc:
            raise _Bad(f"attachment {name!r} fails its CRC check")
        self.res.attachments.append(Attachment(name, media_type, data, log_time, create_time))

    # -- whole file -------------------------------------------------------------------------
    def _fail(self, kind: str, offset: int, text: str) -> ScanResult:
        self.res.problem_kind = kind
        self.res.problem_offset = offset
        self.res.problem = text
        return self.res

    def run(self) -> ScanResult:
        data = self.data
        n = len(data)
        if n == 0:
            return self._fail("truncated", 0, "the file is empty (0 bytes)")
        if n < len(MAGIC) or data[:len(MAGIC)] != MAGIC:
            if MAGIC.startswith(data[:len(MAGIC)]):
                return self._fail("truncated", 0, f"the file ends after {n} bytes, inside the "
                                  "MCAP magic")
            return self._fail("corrupted", 0, "not an MCAP file (the first 8 bytes are not the "
                              "MCAP magic)")
        return self._walk(len(MAGIC), first=True)

    def _walk(self, pos: int, first: bool) -> ScanResult:
        """Read records from ``pos`` to the footer, or to the first problem."""
        data, buf, res = self.data, self.buf, self.res
        n = len(data)
        res.valid_end = pos
        while True:
            if pos >= n:
                return self._fail("truncated", pos, f"the file ends at byte {pos} without a "
                                  "footer (the writer did not finish: killed or still "
                                  "recording?)")
            if pos + 9 > n:
                return self._fail("truncated", pos, f"the file ends inside a record header at "
                                  f"byte {pos}")
            op = data[pos]
            (length,) = struct.unpack_from("<Q", data, pos + 1)
            stop = pos + 9 + length
            name = OPCODE_NAMES.get(op, f"0x{op:02x}")
            if stop > n:
                return self._fail("truncated", pos, f"{name} record at byte {pos} needs "
                                  f"{length} bytes, only {n - pos - 9} are left (file cut off, "
                                  "or a corrupted length)")
            if first and op != OP_HEADER:
                return self._fail("corrupted", pos, f"the first record is {name}, not Header")
            c = _Cursor(buf, pos + 9, stop)
            try:
                if op == OP_HEADER:
                    if not first:
                        raise _Bad("a second Header record")
                    res.profile, res.library = c.string(), c.string()
                elif op == OP_CHUNK:
                    self._chunk(c)
                elif op == OP_SCHEMA:
                    self._schema(c, res.schemas)
                elif op == OP_CHANNEL:
                    self._channel(c, res.schemas, res.channels)
                elif op == OP_MESSAGE:
                    m = self._message(c, res.channels)
                    if m is not None:
                        res.messages.append(m)
                elif op == OP_ATTACHMENT:
                    self._attachment(c, pos + 9)
                elif op == OP_METADATA:
                    res.metadata.append((c.string(), c.map()))
                elif op == OP_DATA_END:
                    crc = c.u32()
                    if crc and zlib.crc32(buf[:pos]) != crc:
                        raise _Bad("the data section fails its CRC check (DataEnd)")
                elif op == OP_MESSAGE_INDEX:
                    # rebuilt by repair, but checked: a damaged opcode must not turn a chunk
                    # into a skipped "index" and silently drop its messages
                    cid = c.u16()
                    length = c.u32()
                    if length % 16 or c.pos + length != stop or \
                            (cid not in res.channels and not self.lenient):
                        raise _Bad("malformed MessageIndex record")
                elif op == OP_FOOTER:
                    raise _Bad("Footer before DataEnd")
                else:  # summary records, user records: not in a data section flexlink reads
                    raise _Bad(f"unexpected record type {name} in the data section")
            except (_Bad, struct.error) as exc:
                return self._fail("unsupported" if "unsupported" in str(exc) else "corrupted",
                                  pos, f"{name} record at byte {pos}: {exc}")
            first = False
            pos = stop
            res.valid_end = pos
            if op == OP_DATA_END:
                break
        return self._summary(pos)

    def _next_chunk(self, pos: int) -> int | None:
        """Offset of the next byte from ``pos`` on that starts a plausible Chunk record.

        Plausible: the record fits in the file, its compression is one MCAP names, its
        records length matches the record length and it carries a CRC (every flexlink chunk
        does), so the chunk's own CRC check decides. None if there is none.
        """
        data, n = self.data, len(self.data)
        while True:
            at = data.find(bytes([OP_CHUNK]), pos)
            if at < 0 or at + 9 + 40 > n:
                return None
            pos = at + 1
            (length,) = struct.unpack_from("<Q", data, at + 1)
            body = at + 9
            if length < 40 or body + length > n:
                continue
            _size, crc, name_len = struct.unpack_from("<QII", data, body + 16)
            if not crc or name_len > 4 or body + 32 + name_len + 8 > n:
                continue
            if data[body + 32:body + 32 + name_len] not in (b"", b"zstd", b"lz4"):
                continue
            (stored,) = struct.unpack_from("<Q", data, body + 32 + name_len)
            if 32 + name_len + 8 + stored == length:
                return at

    def salvage(self) -> ScanResult:
        """After the first problem, keep every sound chunk further on (chunks are independent).

        The first problem stays the one reported; the bytes skipped are listed in
        ``skipped``. Messages whose Channel record was lost are dropped and counted.
        """
        res = self.res
        if res.problem_offset is None or res.complete or not res.profile:
            return res
        first = (res.problem_kind, res.problem_offset, res.problem)
        self.lenient = True
        skip_from = res.problem_offset
        pos = skip_from + 1
        while True:
            at = self._next_chunk(pos)
            if at is None:
                res.skipped.append((skip_from, res.size))
                break
            res.skipped.append((skip_from, at))
            chunks = res.chunks
            res.problem = None
            self._walk(at, first=False)
            res.salvaged_chunks += res.chunks - chunks
            if res.problem is None:  # reached a sound footer (a data-section CRC of 0)
                break
            skip_from = res.problem_offset
            pos = max(skip_from, at) + 1
        res.skipped = [(a, b) for a, b in res.skipped if b > a]
        res.problem_kind, res.problem_offset, res.problem = first
        res.complete = False
        return res

    def _summary(self, start: int) -> ScanResult:
        data, n = self.data, len(self.data)
        pos = start
        while True:
            if pos + 9 > n:
                return self._fail("truncated", pos, f"the file ends in the summary at byte {pos}"
                                  " (no footer)")
            op = data[pos]
            (length,) = struct.unpack_from("<Q", data, pos + 1)
            if op == OP_FOOTER:
                break
            if op not in _SUMMARY_OPS and op < 0x80:
                return self._fail("corrupted", pos, f"unexpected record type 0x{op:02x} in the "
                                  f"summary at byte {pos}")
            if pos + 9 + length > n:
                return self._fail("truncated", pos, f"summary record at byte {pos} runs past "
                                  "the end of the file")
            if op in (OP_SCHEMA, OP_CHANNEL):
                # topics that never got a message exist only in the summary
                c = _Cursor(self.buf, pos + 9, pos + 9 + length)
                try:
                    if op == OP_SCHEMA:
                        found: dict = {}
                        self._schema(c, found)
                        for sid, sch in found.items():
                            self.res.schemas.setdefault(sid, sch)
                    else:
                        found = {}
                        self._channel(c, self.res.schemas, found)
                        for cid, ch in found.items():
                            self.res.channels.setdefault(cid, ch)
                except (_Bad, struct.error) as exc:
                    return self._fail("corrupted", pos, f"summary record at byte {pos}: {exc}")
            pos += 9 + length
        if length != 20 or pos + _FOOTER_SIZE + len(MAGIC) != n:
            return self._fail("corrupted" if pos + _FOOTER_SIZE + len(MAGIC) <= n else
                              "truncated", pos, f"the footer at byte {pos} is malformed or "
                              "not at the end of the file")
        summary_start, _summary_offset_start, crc = struct.unpack_from("<QQI", data, pos + 9)
        if data[n - len(MAGIC):] != MAGIC:
            return self._fail("corrupted", n - len(MAGIC), "the closing MCAP magic is wrong")
        if summary_start not in (0, start):
            return self._fail("corrupted", pos, f"the footer says the summary starts at byte "
                              f"{summary_start}, it starts at {start}")
        if crc and zlib.crc32(self.buf[start:pos + 9 + 16]) != crc:
            return self._fail("corrupted", pos, "the summary fails its CRC check (footer)")
        self.res.complete = True
        return self.res


def scan_mcap(path: str | Path, *, strict: bool = True, salvage: bool = False) -> ScanResult:
    """Read every record of an MCAP file, checking lengths and CRCs.

    Parameters
    ----------
    path : str or Path
        The .mcap file.
    strict : bool
        Raise on the first problem (default). With False, return what was read before it;
        ``result.problem`` then says what is wrong and where.
    salvage : bool
        With strict=False: also keep every sound chunk after the damage (MCAP chunks are
        independent; `flexlink bag repair` does this), not only what comes before it.

    Returns
    -------
    ScanResult
        Schemas, channels, messages (file order), metadata records and attachments.

    Raises
    ------
    BagError
        The file cannot be read, or (strict) is empty, truncated, corrupted or unsupported.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise BagError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise BagError(f"{path}: is a directory, not an .mcap file") from None
    except OSError as exc:
        raise BagError(f"{path}: cannot read: {exc.strerror}") from None
    scanner = _Scanner(path, data)
    res = scanner.run()
    if salvage and not strict and res.problem:
        res = scanner.salvage()
    if strict and res.problem:
        hint = ""
        if res.problem_kind in ("truncated", "corrupted") and res.size > 0:
            hint = f"; `flexlink bag repair {path.parent}` recovers the readable part"
        raise BagError(f"{path}: {res.problem_kind}: {res.problem}{hint}")
    return res
