"""The overhead controller's driver on a real pty: the bytes against KiloGUI's
protocol, the emulated OHC decoding every command, bootloading a HEX file,
the port pulled mid-session, and the twin's robots obeying it all."""
import os
import tty

import numpy as np
import pytest

from arena.config import config_from_dict
from arena.errors import ConfigError
from deploy.cli import main
from light_driver.ohc import COMMANDS, OhcConfig, OhcError, OverheadController, ohc_config
from light_driver.ohc_protocol import (BOOT, BOOTPGM_SIZE, PACKET_SIZE, RUN, VOLTAGE, WAKEUP, HexFileError,
                                       OhcProtocolError, message_packet, page_packet, pages, parse_packet,
                                       read_hex, stop_packet, write_hex)
from sim.ohc_emulator import BOOTPAGE, FORWARDMSG, LEDTOGGLE, STOP, OhcEmulator


@pytest.fixture
def emu(tmp_path):
    e = OhcEmulator(link_path=str(tmp_path / "ttyOHC"))
    yield e
    e.close()


def _ohc(path, **kw):
    return OverheadController(path, OhcConfig(port=path, hold_s=0.02, wake_hold_s=0.02, boot_s=0.0,
                                              page_interval_s=0.0, **kw))


# ---------------------------------------------------------------- bytes

def test_packets_are_kilogui_bytes():
    run = message_packet(RUN)
    assert len(run) == PACKET_SIZE == 132
    assert run[0] == 0x55 and run[1] == 2 and run[2:11] == bytes(9) and run[11] == 0x88
    assert run[12:131] == bytes(119)
    assert run[131] == 0x55 ^ 2 ^ 0x88              # KiloGUI: header ^ FORWARDMSG ^ type
    stop = stop_packet()
    assert stop[:2] == b"\x55\x00" and stop[2:131] == bytes(129) and stop[131] == 0x55
    data = bytes(range(1, 10))
    m = message_packet(0x42, data)
    c = 0x55 ^ 2 ^ 0x42
    for b in data:
        c ^= b
    assert m[2:11] == data and m[11] == 0x42 and m[131] == c
    page = bytes((7 * i) & 0xFF for i in range(128))
    p = page_packet(5, page)
    c = 0x55 ^ 4 ^ 5
    for b in page:
        c ^= b
    assert p[:3] == b"\x55\x04\x05" and p[3:131] == page and p[131] == c
    assert parse_packet(p).payload[1:] == page
    with pytest.raises(OhcProtocolError, match="checksum"):
        parse_packet(p[:-1] + bytes((p[-1] ^ 1,)))
    with pytest.raises(OhcProtocolError, match="9 data bytes"):
        message_packet(RUN, bytes(10))


def test_driver_writes_exactly_the_protocol_bytes_on_a_raw_pty():
    master, slave = os.openpty()
    tty.setraw(master)
    os.set_blocking(master, False)
    ohc = _ohc(os.ttyname(slave))
    try:
        ohc.run()
        got = b""
        while True:
            try:
                chunk = os.read(master, 4096)
            except BlockingIOError:
                break
            got += chunk
        assert got == message_packet(RUN) + stop_packet()
    finally:
        ohc.close()
        os.close(master)
        os.close(slave)


# ---------------------------------------------------------------- the emulated OHC

def test_emulator_decodes_every_command_the_driver_sends(emu):
    with _ohc(emu.path) as ohc:
        for name in COMMANDS:
            ohc.command(name)
        ohc.led_toggle()
    assert emu.wait_for(2 * len(COMMANDS) + 1)
    kinds = [(p.ptype, p.msg_type) for p in emu.packets]
    want = []
    for name, t in COMMANDS.items():
        want += [(FORWARDMSG, t), (STOP, None)]
    assert kinds == want + [(LEDTOGGLE, None)]
    assert emu.led and emu.broadcasting is None and emu.bad_bytes == 0


def test_emulator_resynchronises_after_garbage(emu):
    with _ohc(emu.path) as ohc:
        ohc.send(b"\x55\x01\x02garbage" + message_packet(VOLTAGE)[:40])   # a torn packet
        ohc.start(VOLTAGE)
    assert emu.wait_for(1)
    assert emu.packets[-1].msg_type == VOLTAGE and emu.broadcasting == (VOLTAGE, bytes(9))
    assert emu.bad_bytes > 0


def test_flash_a_hex_file_page_by_page(emu, tmp_path):
    image = bytes(np.random.default_rng(3).integers(0, 256, 1000, dtype=np.uint8))
    hexfile = tmp_path / "prog.hex"
    hexfile.write_text(write_hex(image))
    assert read_hex(hexfile) == image
    with _ohc(emu.path) as ohc:
        n = ohc.flash(read_hex(hexfile), rounds=2)
    assert n == 8
    assert emu.wait_for(1 + 2 * 9 + 1)
    types = [(p.ptype, p.msg_type, p.page) for p in emu.packets]
    assert types[0] == (FORWARDMSG, BOOT, None)
    one_round = [(FORWARDMSG, BOOTPGM_SIZE, None)] + [(BOOTPAGE, None, i) for i in range(8)]
    assert types[1:] == one_round * 2 + [(STOP, None, None)]
    assert emu.page_total == 8
    assert emu.image() == b"".join(pages(image)) and emu.image()[:1000] == image
    assert emu.image()[1000:] == b"\xff" * 24


def test_hex_errors_name_the_file_and_line(tmp_path):
    bad = tmp_path / "bad.hex"
    good = write_hex(bytes(range(32))).splitlines()
    bad.write_text("\n".join([good[0], good[1][:-2] + "00", good[2]]) + "\n")
    with pytest.raises(HexFileError, match=r"bad.hex, line 2: record checksum"):
        read_hex(bad)
    bad.write_text(good[0] + "\n")
    with pytest.raises(HexFileError, match="no end-of-file"):
        read_hex(bad)
    with pytest.raises(HexFileError, match="no such file"):
        read_hex(tmp_path / "none.hex")
    with pytest.raises(OhcProtocolError, match="at most 220"):
        pages(bytes(221 * 128))


# ---------------------------------------------------------------- the port pulled

def test_pulled_port_gives_a_clear_error_and_the_driver_recovers(emu):
    ohc = _ohc(emu.path)
    ohc.run()
    assert emu.wait_for(2)
    emu.vanish()
    with pytest.raises(OhcError, match=f"OHC on {emu.path}: "):
        ohc.pause()
    with pytest.raises(OhcError, match="cannot open"):
        ohc.pause()                                   # still unplugged
    assert ohc.link == "down" and ohc.failures == 2
    emu.restore()
    ohc.pause()                                       # plugged back in: opens again
    assert emu.wait_for(4) and emu.messages()[-1] == WAKEUP
    ohc.close()


def test_cli_with_the_ohc_unplugged_prints_one_line_and_exits_2(emu, capsys):
    emu.vanish()
    assert main(["robots", "run", "--port", emu.path, "--hold", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"kbarena: OHC on {emu.path}: cannot open") and "\n" not in err


def test_cli_commands_reach_the_emulator(emu, tmp_path, capsys):
    cfgfile = tmp_path / "arena.toml"
    cfgfile.write_text(f'[ohc]\nport = "{emu.path}"\nhold_s = 0.01\n')
    assert main(["robots", "voltage", "--config", str(cfgfile)]) == 0
    assert "green > 682" in capsys.readouterr().out
    image = bytes(range(200))
    hexfile = tmp_path / "p.hex"
    hexfile.write_text(write_hex(image))
    assert main(["robots", "flash", str(hexfile), "--config", str(cfgfile), "--boot-seconds", "0",
                 "--rounds", "1", "--page-interval", "0"]) == 0
    assert emu.wait_for(2 + 1 + 1 + 2 + 1)
    assert emu.messages()[0] == VOLTAGE and emu.image()[:200] == image


def test_ohc_config_section_errors():
    cfg = ohc_config(config_from_dict({"ohc": {"port": "/dev/ttyUSB0", "hold_s": 2.5}}, "a.toml"))
    assert cfg.port == "/dev/ttyUSB0" and cfg.hold_s == 2.5 and cfg.baudrate == 38400
    assert ohc_config(config_from_dict({})) is None
    with pytest.raises(ConfigError, match="a.toml, key 'ohc.port'"):
        ohc_config(config_from_dict({"ohc": {"hold_s": 1.0}}, "a.toml"))
    with pytest.raises(ConfigError, match="ohc.hodl_s"):
        ohc_config(config_from_dict({"ohc": {"port": "/dev/x", "hodl_s": 1.0}}, "a.toml"))


# ---------------------------------------------------------------- the twin's robots obey

def test_twin_robots_obey_the_emulated_ohc(tmp_path):
    from sim.firmware_model import BOOTLOADER, IDLE, RUNNING
    from sim.world import Twin

    tw = Twin(config_from_dict({"robots": {"count": 6, "model": "firmware"}}), seed=1)
    emu = OhcEmulator(link_path=str(tmp_path / "ttyOHC"), sink=tw.model.ohc)
    try:
        with _ohc(emu.path) as ohc:
            ohc.pause()
            assert emu.wait_for(2)
            tw.advance(0.5)
            assert (tw.model.mode == IDLE).all() and (tw.model.motors == 0).all()
            ohc.run()
            assert emu.wait_for(4)
            tw.advance(0.5)
            assert (tw.model.mode == RUNNING).all()
            image = bytes(range(256)) * 2
            ohc.flash(image, rounds=1)
            assert emu.wait_for(4 + 1 + 5 + 1)
            tw.advance(0.1)
            assert tw.model.flashed == image and (tw.model.mode == IDLE).all()
            ohc.command("run")
            assert emu.wait_for(13)
            tw.advance(0.1)
            assert (tw.model.mode == RUNNING).all() and BOOTLOADER not in tw.model.mode
    finally:
        emu.close()
