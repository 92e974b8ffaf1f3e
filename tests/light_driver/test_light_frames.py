"""Byte-exact frames against the protocol descriptions (Enttec Pro, Open DMX, the lamp DBC)."""
import numpy as np
import pytest

from arena.light_config import FixtureConfig
from light_driver.can_protocol import LampProtocol, counter_fresh, crc8_j1850, frame_checksum
from light_driver.dmx_map import ChannelMap
from light_driver.enttec import (EnttecParser, enttec_dmx_frame, enttec_message, enttec_params_message,
                                 open_dmx_frame)


def test_enttec_send_dmx_label6_is_byte_exact_and_padded_to_24_slots():
    f = enttec_dmx_frame(bytes([1, 2, 3]))
    # 0x7E, label 6, length 25 = start code + 24 slots (LSB, MSB), payload, 0xE7
    assert f == bytes([0x7E, 0x06, 0x19, 0x00, 0x00, 1, 2, 3] + [0] * 21 + [0xE7])


def test_enttec_full_universe_length_field():
    f = enttec_dmx_frame(np.arange(512) % 256)
    assert f[:5] == bytes([0x7E, 0x06, 0x01, 0x02, 0x00])  # 513 = 0x0201
    assert len(f) == 5 + 512 + 1 and f[-1] == 0xE7 and f[5] == 0 and f[-2] == 511 % 256


def test_enttec_set_params_label4():
    # break 96 us = 9 ticks of 10.67 us, MAB 12 us -> 2 ticks, 40 packets/s
    assert enttec_params_message(96.0, 12.0, 40) == bytes([0x7E, 0x04, 0x05, 0x00, 0x00, 0x00, 0x09, 0x02, 0x28, 0xE7])
    with pytest.raises(ValueError):
        enttec_params_message(50.0, 12.0, 40)
    with pytest.raises(ValueError):
        enttec_dmx_frame(bytes(513))


def test_enttec_parser_resyncs_over_garbage_and_split_chunks():
    a, b = enttec_dmx_frame(bytes([9] * 30)), enttec_params_message()
    stream = b"\x00\xffjunk" + a + b"\x7e\x06\xff\xff" + b
    p = EnttecParser()
    msgs = []
    for i in range(0, len(stream), 7):
        msgs += p.feed(stream[i:i + 7])
    assert [m.label for m in msgs] == [6, 4]
    assert msgs[0].payload == bytes([0] + [9] * 30)
    assert msgs[1].payload == bytes([0, 0, 9, 2, 40])
    assert enttec_message(6, b"")[2:4] == b"\x00\x00"


def test_open_dmx_frame_is_start_code_plus_full_universe():
    f = open_dmx_frame(bytes([5, 6]))
    assert len(f) == 513 and f[:3] == bytes([0, 5, 6]) and set(f[3:]) == {0}


def test_open_dmx_send_orders_break_mab_then_data():
    from light_driver.enttec import open_dmx_send
    events = []

    class Port:
        def __setattr__(self, k, v):
            events.append((k, v))

        def write(self, data):
            events.append(("write", len(data)))

    open_dmx_send(Port(), open_dmx_frame(b""), 100e-6, 16e-6)
    assert events == [("break_condition", True), ("break_condition", False), ("write", 513)]
    with pytest.raises(ValueError):
        open_dmx_send(Port(), b"", 50e-6, 16e-6)


def test_channel_map_writes_16_bit_pan_tilt_msb_then_lsb():
    m = ChannelMap(FixtureConfig(address=10), 512)
    u = m.universe(270.0, 67.5, 1.0, True)
    # pan 270/540 of 65535 = 32768 (0x8000), tilt 67.5/270 -> 16384 (0x4000)
    assert list(u[9:16]) == [0x80, 0x00, 0x40, 0x00, 0, 255, 255]
    u = m.universe(540.0, 0.0, 0.0, False)
    assert list(u[9:16]) == [0xFF, 0xFF, 0x00, 0x00, 0, 0, 0]
    d = m.decode(m.universe(123.4, 200.0, 0.5, True))
    assert abs(d["pan"] - 123.4) < 540 / 65535 and abs(d["tilt"] - 200.0) < 270 / 65535
    assert d["shutter_open"] and abs(d["dimmer"] - 0.5) < 1 / 255


def test_channel_map_fixed_channels_and_invert():
    fx = FixtureConfig(address=1, fixed={8: 17}, pan_invert=True)
    u = ChannelMap(fx, 24).universe(0.0, 0.0, 0.0, False)
    assert u[7] == 17 and u[0] == 0xFF and u[1] == 0xFF


def _crc8_bitwise(data):
    # SAE J1850: poly 0x1D, init 0xFF, xorout 0xFF, no reflection
    c = 0xFF
    for b in data:
        c ^= b
        for _ in range(8):
            c = ((c << 1) ^ 0x1D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
    return c ^ 0xFF


def test_crc8_j1850_check_value():
    assert crc8_j1850(b"123456789") == 0x4B
    for data in (b"", b"\x00", bytes(range(9))):
        assert crc8_j1850(data) == _crc8_bitwise(data)


def test_lamp_command_frame_is_byte_exact():
    p = LampProtocol(node_id=1)
    assert p.cmd_id == 0x201 and p.status_id == 0x211 and p.heartbeat_id == 0x701
    data = p.encode_command(270.0, 135.5, 1.0, True, 3)
    # pan 27000 = 0x6978, tilt 13550 = 0x34EE little endian; dimmer 255; shutter bit 0; counter low nibble of byte 6
    body = bytes([0x78, 0x69, 0xEE, 0x34, 0xFF, 0x01, 0x03])
    assert data[:7] == body
    assert data[7] == _crc8_bitwise(bytes([0x01, 0x02]) + body)
    d = p.decode_command(data)
    assert d["pan_deg"] == 270.0 and d["tilt_deg"] == 135.5 and d["counter"] == 3 and d["shutter_open"] == 1


def test_lamp_frames_reject_a_bad_checksum_and_out_of_range_values():
    from light_driver.can_protocol import ChecksumError
    p = LampProtocol()
    data = bytearray(p.encode_command(10.0, 20.0, 0.0, False, 1))
    data[7] ^= 0x01
    with pytest.raises(ChecksumError):
        p.decode_command(bytes(data))
    with pytest.raises(Exception):
        p.encode_command(600.0, 20.0, 0.0, False, 1)  # cantools refuses out-of-range pan
    s = p.encode_status(1.0, 2.0, 0.0, False, 5, ("fault_timeout", "fault_motor"))
    assert p.decode_status(s)["faults"] == ("fault_timeout", "fault_motor")
    assert frame_checksum(p.status_id, s) == s[7]


def test_rolling_counter_freshness():
    assert counter_fresh(None, 0)
    assert counter_fresh(15, 0) and counter_fresh(3, 10)
    assert not counter_fresh(3, 3)  # stuck
    assert not counter_fresh(3, 2) and not counter_fresh(3, 11)  # older
