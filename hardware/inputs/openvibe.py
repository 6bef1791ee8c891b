"""A client of OpenViBE's "TCP Writer" box (raw output of a Signal or StreamedMatrix stream).

Protocol (OpenViBE box documentation, "TCP Writer", versions 1.0-3.x; the box's source
``ovpCBoxAlgorithmTCPWriter.cpp``): the box is a TCP server. To every client that connects it first
sends a 32-byte header of eight uint32 words::

    offset  0  format version      network byte order (big-endian); 1
    offset  4  endianness          network byte order; 0 unknown, 1 little, 2 big, 3 pdp
    offset  8  sampling frequency  in the stream's byte order (0 for a StreamedMatrix)
    offset 12  number of channels  in the stream's byte order
    offset 16  samples per chunk   in the stream's byte order
    offset 20  reserved0, reserved1, reserved2 (padding, so that float64 readers stay aligned)

then float64 values in the stream's byte order, one chunk of ``channels * samples_per_chunk`` values
per OpenViBE chunk. The order inside a chunk changed between releases: OpenViBE 1.x documents and
sends ``[samples x channels]`` (all channels of one sample, then the next sample: ``sample_major``);
the 0.x and the 2.x sources send the matrix buffer untransposed, ``[channels x samples]``
(``channel_major``). For one sample per chunk (a classifier's probability vector, the usual case) both
are the same. The client takes ``layout`` (default ``"channel_major"``, OpenViBE 2.x/3.x).

:meth:`OpenVibeTcpClient.poll` reads whatever bytes the socket holds (non-blocking), keeps a partial
chunk for the next poll, and returns one :class:`~hardware.inputs.base.Sample` per sample of every
complete chunk, stamped with ``now_s`` (the stream carries no time stamps).
"""

from __future__ import annotations

import socket
import struct
import time

import numpy as np

from bcijax.errors import InvalidParameter

from .base import (
    DEFAULT_PROB_TOL,
    ClosingSource,
    InputError,
    Sample,
    Validator,
    check_kind,
    check_n_channels,
    check_prob_tol,
    default_channels,
)

HEADER_BYTES = 32
FORMAT_VERSION = 1
ENDIANNESS = {1: "<", 2: ">"}  # the header's code -> struct byte order; 0 (unknown) and 3 (pdp) refused
ENDIANNESS_NAMES = {0: "unknown", 1: "little", 2: "big", 3: "pdp"}
LAYOUTS = ("channel_major", "sample_major")
#: Refuse absurd chunk sizes (a misread header) before allocating for them.
MAX_SAMPLES_PER_CHUNK = 65536
RECV_BYTES = 65536


class TcpWriterHeader:
    """The TCP Writer's 32-byte header, parsed and checked (:meth:`parse`)."""

    def __init__(self, version: int, endianness: int, frequency_hz: int, n_channels: int, per_chunk: int):
        self.version, self.endianness = version, endianness
        self.frequency_hz, self.n_channels, self.samples_per_chunk = frequency_hz, n_channels, per_chunk

    @classmethod
    def parse(cls, data: bytes, where: str) -> TcpWriterHeader:
        """Parse ``data`` (32 bytes); raise :class:`InputError` naming the bad field and its rule."""
        if len(data) != HEADER_BYTES:
            raise InputError(where, f"header has {len(data)} bytes, the TCP Writer sends {HEADER_BYTES}")
        version, endianness = struct.unpack(">II", data[:8])
        if version != FORMAT_VERSION:
            raise InputError(
                where, f"header format version={version} (bytes {data[:4].hex()}), must be {FORMAT_VERSION}"
            )
        if endianness not in ENDIANNESS:
            name = ENDIANNESS_NAMES.get(endianness, "not a code")
            raise InputError(where, f"header endianness={endianness} ({name}), must be 1 (little) or 2 (big)")
        freq, n_channels, per_chunk, *_reserved = struct.unpack(ENDIANNESS[endianness] + "6I", data[8:])
        if not 1 <= per_chunk <= MAX_SAMPLES_PER_CHUNK:
            raise InputError(
                where, f"header samples per chunk={per_chunk}, must be in [1, {MAX_SAMPLES_PER_CHUNK}]"
            )
        return cls(version, endianness, freq, n_channels, per_chunk)


class OpenVibeTcpClient(ClosingSource):
    """Reads classifier probabilities (or decoder pairs) from an OpenViBE TCP Writer box.

    ``n_channels``: channels the box must send (4 classifier classes; 2 for ``kind="decoder"``:
    ``[action_index, p_error]``). ``layout``: order of values inside a chunk (module docstring).
    """

    def __init__(
        self,
        host: str,
        port: int,
        n_channels: int | None = None,
        kind: str = "classifier",
        layout: str = "channel_major",
        prob_tol: float = DEFAULT_PROB_TOL,
    ):
        self.kind = check_kind(kind)
        self.n_channels = check_n_channels(
            self.kind, default_channels(self.kind) if n_channels is None else n_channels
        )
        if isinstance(port, bool) or not isinstance(port, int) or not 0 < port < 65536:
            raise InvalidParameter("port", port, "must be an integer in [1, 65535]")
        if layout not in LAYOUTS:
            raise InvalidParameter("layout", layout, f"must be one of {LAYOUTS}")
        self.host, self.port, self.layout = str(host), port, layout
        self.prob_tol = check_prob_tol(prob_tol)
        self.header: TcpWriterHeader | None = None
        self._sock: socket.socket | None = None
        self._buffer = bytearray()
        self._closed_by_peer = False
        self._validate = Validator(self.kind, self.n_channels, self.prob_tol)

    @property
    def where(self) -> str:
        return f"OpenViBE TCP Writer at {self.host}:{self.port}"

    def open(self, timeout_s: float = 5.0) -> None:
        """Connect and read the header within ``timeout_s``; check the version, byte order and channels."""
        self.close()  # a second open() replaces the first connection
        if not timeout_s > 0:
            raise InputError(self.where, f"timeout_s={timeout_s!r} must be > 0")
        deadline = time.monotonic() + timeout_s
        try:
            sock = socket.create_connection((self.host, self.port), timeout=timeout_s)
        except OSError as exc:
            raise InputError(self.where, f"could not connect within {timeout_s:g} s ({exc})") from exc
        try:
            data = bytearray()
            while len(data) < HEADER_BYTES:
                sock.settimeout(max(1e-3, deadline - time.monotonic()))
                part = sock.recv(HEADER_BYTES - len(data))
                if not part:
                    raise InputError(self.where, f"connection closed after {len(data)} of 32 header bytes")
                data += part
            header = TcpWriterHeader.parse(bytes(data), self.where)
            if header.n_channels != self.n_channels:
                raise InputError(
                    self.where,
                    f"header channels={header.n_channels}, a {self.kind} stream must have {self.n_channels}",
                )
        except TimeoutError as exc:
            sock.close()
            raise InputError(self.where, f"no complete header within {timeout_s:g} s") from exc
        except BaseException:
            sock.close()
            raise
        sock.setblocking(False)
        self._sock, self.header = sock, header
        self._dtype = np.dtype(ENDIANNESS[header.endianness] + "f8")
        self._chunk_bytes = 8 * header.n_channels * header.samples_per_chunk
        self._buffer.clear()
        self._closed_by_peer = False

    def _read_available(self) -> None:
        while True:
            try:
                part = self._sock.recv(RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                raise InputError(self.where, f"connection error ({exc})") from exc
            if not part:
                self._closed_by_peer = True
                return
            self._buffer += part

    def poll(self, now_s: float) -> list[Sample]:
        """Every sample of every complete chunk received since the last poll, stamped ``now_s``.

        A partial chunk stays buffered. When the box has closed the connection, the complete chunks
        still buffered are returned first; the next poll raises :class:`InputError`.
        """
        if self._sock is None:
            raise InputError(self.where, "poll() before open()")
        if not self._closed_by_peer:
            self._read_available()
        n_chunks = len(self._buffer) // self._chunk_bytes
        if n_chunks == 0:
            if self._closed_by_peer:
                left = len(self._buffer)
                raise InputError(
                    self.where, f"the connection was closed by the box ({left} bytes of a chunk left)"
                )
            return []
        used = n_chunks * self._chunk_bytes
        flat = np.frombuffer(bytes(self._buffer[:used]), dtype=self._dtype).astype(np.float64)
        del self._buffer[:used]
        per_chunk, n_ch = self.header.samples_per_chunk, self.header.n_channels
        if self.layout == "sample_major":
            rows = flat.reshape(n_chunks * per_chunk, n_ch)
        else:
            rows = flat.reshape(n_chunks, n_ch, per_chunk).transpose(0, 2, 1).reshape(-1, n_ch)
        return [self._validate(now_s, row) for row in rows]

    def close(self) -> None:
        """Close the connection (idempotent)."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None
