"""Base-station mote reader for a serial port (thesis Ch.3 §5.1.1).

The photocell motes of the thesis (MICA2 + MTS310CA, TinyOS) radio a message
when the flashlight beam is broken; one mote on a MIB510 serial board acts as
the base station and forwards the messages to the PC over a serial line.  This
package reads that line, decodes the messages and calls
``sink.submit(f"{prefix}{node_id}", t_detect)`` once per detection (see
:mod:`sensorcal_jax.acquisition.sink`).  It is pure Python plus pyserial (no
JAX) and is meant to run for hours unattended::

    python -m sensorcal_jax.acquisition.serial /dev/ttyUSB0 --events-csv events.csv
    python -m sensorcal_jax.acquisition.serial /dev/ttyUSB0 --server host:7070 --token-file tok

By role: :mod:`.framing` (the wire protocols: TinyOS 2.x serial frames and text
lines, CRC, encoders), :mod:`.decoders` (incremental decoders and the duplicate
filter), :mod:`.reader` (:class:`SerialReader`: port, reopen, submit) and
:mod:`.cli` (the command line).  Everything is re-exported here.

Time base
---------
``t_detect`` is ``time.time()`` on the PC when the bytes carrying the event came
off the port (one stamp per ``read``; a frame at 57600 baud takes about 4 ms).
The mote's own ``counter`` is kept in :class:`MoteEvent` for those who want it
but is *not* used as time: mote clocks are unsynchronised and reset on reboot.
"""

from __future__ import annotations

# pyserial (absolute import, not this package), kept as this package's `serial` attribute: callers and
# test_module_imports_pyserial_not_jax check that m.serial is pyserial, so it is imported though unused here.
import serial  # noqa: F401

from . import cli, decoders, framing, reader
from .cli import *  # noqa: F403
from .decoders import *  # noqa: F403
from .framing import *  # noqa: F403
from .reader import *  # noqa: F403

# the names are each module's own list, written once there
__all__ = [*framing.__all__, *decoders.__all__, *reader.__all__, *cli.__all__]
