"""An SDO server that treats garbage as a device does (CiA 301 7.2.4).

canopen's ``SdoServer`` raises ``struct.error`` on a short frame, packs ``None`` into the abort
of a transfer that was never initiated and prints a traceback for anything else.  This one:

- a frame that is not 8 bytes long is not an SDO request (CiA 301: the SDO data field is
  8 bytes): ignored and counted (``sdo_ignored``), nothing is sent;
- an unknown command specifier, a segment without an initiated transfer or a block transfer
  (not supported here) gets the abort 0x05040001, a toggle error 0x05030000, a segmented
  download larger than any object of the dictionary 0x05040005; every abort is counted
  (``sdo_aborted``) and carries the index and subindex of the request (of the transfer
  under way for a segment, 0 when there is none);
- an abort request from the client ends the transfer under way (no answer, CiA 301);
- anything the object dictionary side raises is the general abort 0x08000000, logged at
  debug level only: no traceback reaches stderr.
"""

from __future__ import annotations

import logging
import struct
from collections import Counter
from typing import Any

from canopen.sdo import SdoAbortedError, SdoServer
from canopen.sdo.constants import (
    EXPEDITED,
    REQUEST_ABORTED,
    REQUEST_BLOCK_DOWNLOAD,
    REQUEST_BLOCK_UPLOAD,
    REQUEST_DOWNLOAD,
    REQUEST_SEGMENT_DOWNLOAD,
    REQUEST_SEGMENT_UPLOAD,
    REQUEST_UPLOAD,
    RESPONSE_ABORTED,
    SDO_STRUCT,
    SIZE_SPECIFIED,
)

log = logging.getLogger(__name__)

ABORT_TOGGLE = 0x05030000
ABORT_COMMAND = 0x05040001
ABORT_OUT_OF_MEMORY = 0x05040005
ABORT_NOT_IN_OD = 0x06020000
ABORT_GENERAL = 0x08000000
MAX_SEGMENTED = 1024  # bytes: no object here is larger (the largest is a 4-byte number)


class RobustSdoServer(SdoServer):
    """canopen's SDO server behind a frame check; counts what it refused in ``counters``."""

    def __init__(self, rx_cobid: int, tx_cobid: int, node: Any, counters: Counter[str]) -> None:
        super().__init__(rx_cobid, tx_cobid, node)
        self.counters = counters
        self._index, self._subindex = 0, 0
        self._upload = False  # a segmented upload is under way
        self._download = False  # a segmented download is under way

    def on_request(self, can_id: int, data: Any, timestamp: float) -> None:
        if len(data) != 8:
            self.counters["sdo_ignored"] += 1
            return
        data = bytes(data)
        command = data[0]
        ccs = command & 0xE0
        try:
            self._dispatch(ccs, command, data)
        except SdoAbortedError as exc:
            self._end_transfer()
            self.abort(exc.code)
        except KeyError:
            self._end_transfer()
            self.abort(ABORT_NOT_IN_OD)
        except Exception as exc:  # the dictionary side failed: a device answers, never dies
            log.debug("SDO 0x%04X:%02X failed: %r", self._index, self._subindex, exc)
            self._end_transfer()
            self.abort(ABORT_GENERAL)

    def _dispatch(self, ccs: int, command: int, data: bytes) -> None:
        if ccs in (REQUEST_UPLOAD, REQUEST_BLOCK_UPLOAD, REQUEST_DOWNLOAD, REQUEST_BLOCK_DOWNLOAD):
            self._end_transfer()
            _, self._index, self._subindex = SDO_STRUCT.unpack_from(data)
        if ccs == REQUEST_UPLOAD:
            self.init_upload(data)
            self._upload = self._buffer is not None and len(self._buffer) > 0
        elif ccs == REQUEST_SEGMENT_UPLOAD:
            if not self._upload:
                raise SdoAbortedError(ABORT_COMMAND)
            if command & 0x10 != self._toggle:
                raise SdoAbortedError(ABORT_TOGGLE)
            self.segmented_upload(command)
            self._upload = bool(self._buffer)
        elif ccs == REQUEST_DOWNLOAD:
            if not command & EXPEDITED and command & SIZE_SPECIFIED:
                (size,) = struct.unpack_from("<L", data, 4)
                if size > MAX_SEGMENTED:
                    raise SdoAbortedError(ABORT_OUT_OF_MEMORY)
            self.init_download(data)
            self._download = not command & EXPEDITED
        elif ccs == REQUEST_SEGMENT_DOWNLOAD:
            self._segment_download(command, data)
        elif ccs == REQUEST_ABORTED:
            (self.last_received_error,) = struct.unpack_from("<L", data, 4)
            self._end_transfer()
        else:  # block transfers (not supported here) and the unused specifier 7
            raise SdoAbortedError(ABORT_COMMAND)

    def _segment_download(self, command: int, data: bytes) -> None:
        if not self._download or self._buffer is None:
            raise SdoAbortedError(ABORT_COMMAND)
        if command & 0x10 != self._toggle:
            raise SdoAbortedError(ABORT_TOGGLE)
        if len(self._buffer) + 7 > MAX_SEGMENTED:
            raise SdoAbortedError(ABORT_OUT_OF_MEMORY)
        last = command & 0x01
        self.segmented_download(command, data)
        if last:
            self._end_transfer()

    def _end_transfer(self) -> None:
        self._upload = self._download = False
        self._buffer = None
        self._toggle = 0

    def abort(self, abort_code: int = ABORT_GENERAL) -> None:
        self.counters["sdo_aborted"] += 1
        index, sub = (self._index or 0) & 0xFFFF, (self._subindex or 0) & 0xFF
        self.send_response(struct.pack("<BHBL", RESPONSE_ABORTED, index, sub, abort_code))
