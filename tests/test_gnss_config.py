"""The GNSS driver configures the u-blox receiver it opens: NAV-PVT at 10 Hz (UBX CFG-VALSET)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from pyubx2 import SET, UBXReader

from fsactors.hw.gnss import SerialGnss, receiver_config

sys.path.insert(0, str(Path(__file__).parent / "helpers"))
from polling import wait_until  # noqa: E402


def parse(raw: bytes):
    return UBXReader.parse(raw, msgmode=SET)  # a command to the receiver


def test_receiver_config_is_nav_pvt_at_the_rate():
    msg = parse(receiver_config(10.0))
    assert msg.identity == "CFG-VALSET" and msg.ram == 1 and msg.flash == 0
    assert (msg.CFG_RATE_MEAS, msg.CFG_RATE_NAV) == (100, 1)
    assert msg.CFG_MSGOUT_UBX_NAV_PVT_USB == 1 and msg.CFG_MSGOUT_UBX_NAV_PVT_UART1 == 1
    assert parse(receiver_config(5.0)).CFG_RATE_MEAS == 200
    with pytest.raises(ValueError):
        receiver_config(50.0)


def test_serial_reader_writes_the_config_when_it_opens():
    master, slave = os.openpty()
    reader = SerialGnss(os.ttyname(slave), init_bytes=receiver_config(10.0), backoff_s=0.01)
    reader.start()
    try:
        got = bytearray()

        def arrived() -> bool:
            try:
                os.set_blocking(master, False)
                got.extend(os.read(master, 256))
            except BlockingIOError:
                pass
            return bytes(got) == receiver_config(10.0)

        assert wait_until(arrived)
        assert reader.connected and reader.connects == 1
    finally:
        reader.stop()
        os.close(master)
        os.close(slave)
