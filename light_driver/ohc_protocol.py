"""The Kilobot overhead controller's (OHC) serial protocol, and Intel HEX.

KiloGUI talks to the OHC at 38400 baud 8N1 in fixed packets of 132 bytes:

    0x55, packet type, 129 payload bytes, checksum

where the checksum is the XOR of the 131 bytes before it (so the XOR of a
whole packet is 0). Packet types: 0 STOP (end the current broadcast),
1 LEDTOGGLE (the OHC's own LED), 2 FORWARDMSG (payload bytes 0..8 are a
Kilobot message's 9 data bytes, byte 9 its type: the OHC broadcasts it over
infrared, again and again, until the next packet), 3 FORWARDRAWMSG,
4 BOOTPAGE (payload byte 0 is a page number, bytes 1..128 the 128 bytes of
that page of the program; the OHC sends it as BOOTPGM_PAGE messages).

Kilobot message types (kilolib): BOOT 0x80 (jump to the bootloader),
BOOTPGM_PAGE, BOOTPGM_SIZE (data byte 0: the number of pages), RESET, SLEEP,
WAKEUP (also KiloGUI's "pause": kilolib's idle state), CHARGE, VOLTAGE (show
the battery on the LED), RUN, READUID, CALIB.

Bootloading, as KiloGUI does it: broadcast BOOT for a while (the robots enter
their bootloader), then repeat rounds of one BOOTPGM_SIZE message followed by
every page, about 130 ms apart, until the robots have them all.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from arena.errors import ArenaError

BAUD = 38400
PACKET_HEADER = 0x55
PAGE_SIZE = 128
PACKET_SIZE = PAGE_SIZE + 4
MAX_PAGES = 220                 # the bootloader sits above 220 pages of program flash

PACKET_STOP, PACKET_LEDTOGGLE, PACKET_FORWARDMSG, PACKET_FORWARDRAWMSG, PACKET_BOOTPAGE = range(5)
PACKET_NAMES = {PACKET_STOP: "stop", PACKET_LEDTOGGLE: "ledtoggle", PACKET_FORWARDMSG: "forwardmsg",
                PACKET_FORWARDRAWMSG: "forwardrawmsg", PACKET_BOOTPAGE: "bootpage"}

BOOT, BOOTPGM_PAGE, BOOTPGM_SIZE, RESET, SLEEP, WAKEUP, CHARGE, VOLTAGE, RUN, READUID, CALIB = range(0x80, 0x8B)
MESSAGE_NAMES = {BOOT: "boot", BOOTPGM_PAGE: "bootpgm_page", BOOTPGM_SIZE: "bootpgm_size", RESET: "reset",
                 SLEEP: "sleep", WAKEUP: "wakeup", CHARGE: "charge", VOLTAGE: "voltage", RUN: "run",
                 READUID: "readuid", CALIB: "calib"}

# What kilolib's VOLTAGE state shows (the LED, RGB() channel levels) for the
# 10-bit battery reading.
VOLTAGE_BANDS = (((0, 3, 0), "green", "> 682"), ((0, 0, 3), "blue", "649..682"),
                 ((3, 3, 0), "yellow", "615..648"), ((3, 0, 0), "red", "<= 614"))


class OhcProtocolError(ArenaError, ValueError):
    pass


class HexFileError(ArenaError, ValueError):
    def __init__(self, file: str, message: str, line: int | None = None):
        where = f"{file}, line {line}" if line is not None else str(file)
        super().__init__(f"{where}: {message}")


def packet(ptype: int, payload: bytes = b"") -> bytes:
    """One OHC packet: header, type, payload padded with zeros to 129 bytes,
    XOR checksum."""
    if not 0 <= ptype <= 255:
        raise OhcProtocolError(f"packet type must fit one byte, got {ptype}")
    if len(payload) > PACKET_SIZE - 3:
        raise OhcProtocolError(f"packet payload of {len(payload)} bytes exceeds {PACKET_SIZE - 3}")
    body = bytearray(PACKET_SIZE)
    body[0] = PACKET_HEADER
    body[1] = ptype
    body[2:2 + len(payload)] = payload
    c = 0
    for b in body[:-1]:
        c ^= b
    body[-1] = c
    return bytes(body)


def message_packet(msg_type: int, data: bytes = b"") -> bytes:
    """FORWARDMSG: the OHC broadcasts the Kilobot message ``msg_type`` with
    up to 9 data bytes until the next packet."""
    if not 0 <= msg_type <= 255:
        raise OhcProtocolError(f"message type must fit one byte, got {msg_type}")
    if len(data) > 9:
        raise OhcProtocolError(f"a Kilobot message carries 9 data bytes, got {len(data)}")
    return packet(PACKET_FORWARDMSG, bytes(data).ljust(9, b"\0") + bytes((msg_type,)))


def stop_packet() -> bytes:
    return packet(PACKET_STOP)


def led_toggle_packet() -> bytes:
    return packet(PACKET_LEDTOGGLE)


def page_packet(page: int, data: bytes) -> bytes:
    if not 0 <= page < MAX_PAGES:
        raise OhcProtocolError(f"page number must be within [0, {MAX_PAGES}), got {page}")
    if len(data) != PAGE_SIZE:
        raise OhcProtocolError(f"a page holds {PAGE_SIZE} bytes, got {len(data)}")
    return packet(PACKET_BOOTPAGE, bytes((page,)) + bytes(data))


def size_packet(pages: int) -> bytes:
    if not 1 <= pages <= MAX_PAGES:
        raise OhcProtocolError(f"a program has 1..{MAX_PAGES} pages, got {pages}")
    return message_packet(BOOTPGM_SIZE, bytes((pages,)))


@dataclass(frozen=True)
class Packet:
    ptype: int
    payload: bytes              # the 129 bytes between type and checksum

    @property
    def name(self) -> str:
        return PACKET_NAMES.get(self.ptype, f"type {self.ptype}")

    @property
    def msg_type(self) -> int | None:
        return self.payload[9] if self.ptype == PACKET_FORWARDMSG else None

    @property
    def msg_data(self) -> bytes:
        return self.payload[:9]


def parse_packet(raw: bytes) -> Packet:
    """A whole packet back, checked: length, header and checksum."""
    if len(raw) != PACKET_SIZE:
        raise OhcProtocolError(f"an OHC packet is {PACKET_SIZE} bytes, got {len(raw)}")
    if raw[0] != PACKET_HEADER:
        raise OhcProtocolError(f"packet header must be 0x55, got 0x{raw[0]:02x}")
    c = 0
    for b in raw:
        c ^= b
    if c:
        raise OhcProtocolError(f"packet checksum does not match (XOR of the packet is 0x{c:02x}, not 0)")
    return Packet(raw[1], bytes(raw[2:-1]))


# ------------------------------------------------------------------ Intel HEX

def read_hex(path: str | Path) -> bytes:
    """A program image from an Intel HEX file (data, end-of-file, extended
    segment and linear address records), gaps filled with 0xFF (erased
    flash). Errors name the file and the line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="ascii")
    except FileNotFoundError:
        raise HexFileError(str(path), "no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise HexFileError(str(path), f"cannot read as an Intel HEX text file ({e})") from None
    mem: dict[int, int] = {}
    base = 0
    ended = False
    for no, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line:
            continue
        if ended:
            raise HexFileError(str(path), "record after the end-of-file record", no)
        if not line.startswith(":"):
            raise HexFileError(str(path), "a record must start with ':'", no)
        try:
            rec = bytes.fromhex(line[1:])
        except ValueError:
            raise HexFileError(str(path), "not hexadecimal", no) from None
        if len(rec) < 5 or len(rec) != rec[0] + 5:
            raise HexFileError(str(path), "record length does not match its byte count", no)
        if sum(rec) & 0xFF:
            raise HexFileError(str(path), "record checksum does not match", no)
        n, addr, kind, data = rec[0], (rec[1] << 8) | rec[2], rec[3], rec[4:4 + rec[0]]
        if kind == 0:
            for k, b in enumerate(data):
                mem[base + addr + k] = b
        elif kind == 1:
            ended = True
        elif kind == 2 and n == 2:
            base = ((data[0] << 8) | data[1]) << 4
        elif kind == 4 and n == 2:
            base = ((data[0] << 8) | data[1]) << 16
        elif kind in (3, 5):
            pass                # start addresses: the bootloader starts programs at 0
        else:
            raise HexFileError(str(path), f"unsupported record type {kind:02x}", no)
    if not ended:
        raise HexFileError(str(path), "no end-of-file record (truncated file?)")
    if not mem:
        raise HexFileError(str(path), "holds no data")
    size = max(mem) + 1
    image = bytearray(b"\xff" * size)
    for a, b in mem.items():
        image[a] = b
    return bytes(image)


def write_hex(image: bytes, line_bytes: int = 16) -> str:
    """``image`` (from address 0) as Intel HEX text."""
    out = []
    for a in range(0, len(image), line_bytes):
        chunk = image[a:a + line_bytes]
        rec = bytes((len(chunk), (a >> 8) & 0xFF, a & 0xFF, 0)) + chunk
        out.append(":" + (rec + bytes(((-sum(rec)) & 0xFF,))).hex().upper())
    out.append(":00000001FF")
    return "\n".join(out) + "\n"


def pages(image: bytes) -> list[bytes]:
    """The image cut into 128-byte pages, the last padded with 0xFF."""
    n = -(-len(image) // PAGE_SIZE)
    if n > MAX_PAGES:
        raise OhcProtocolError(f"program of {len(image)} bytes needs {n} pages; the bootloader takes at most "
                               f"{MAX_PAGES} ({MAX_PAGES * PAGE_SIZE} bytes)")
    padded = image + b"\xff" * (n * PAGE_SIZE - len(image))
    return [padded[i * PAGE_SIZE:(i + 1) * PAGE_SIZE] for i in range(n)]
