"""Power readers for the paper's edge devices, and a sampler that averages power during a benchmark.

* **Jetson** (Orin Nano, and older modules): the on-board INA3221 monitor, through sysfs, either the
  hwmon driver of JetPack 5 / 6 (``/sys/bus/i2c/drivers/ina3221/*/hwmon/hwmon*/in1_label``,
  ``in1_input`` in mV, ``curr1_input`` in mA) or the iio driver of JetPack 4
  (``/sys/bus/i2c/drivers/ina3221x/*/iio:device*/in_power0_input`` in mW, ``rail_name_0``);
  else ``tegrastats`` output (``VDD_IN 5012mW/5012mW``, JetPack 4: ``POM_5V_IN 2133/2133``). The
  power is the module input rail (``VDD_IN`` / ``POM_5V_IN``) when there is one, else the sum of the rails.
* **Raspberry Pi 5**: ``vcgencmd pmic_read_adc`` (``VDD_CORE_A current(7)=2.01320000A``,
  ``VDD_CORE_V volt(15)=0.88000000V``): the sum of ``V x I`` over the PMIC rails that report both.
  That leaves out the 5 V input's own losses and USB devices: a lower bound of the board's power.

The parsers are pure functions of the tools' text, tested on recorded samples (``tests/data``).
Energy per inference = mean power while the benchmark runs x latency: :class:`PowerSampler` polls a
reader in a background thread. None of this measures anything on a machine without these counters.
"""

from __future__ import annotations

import glob
import re
import shutil
import subprocess
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Protocol

from edgenavmamba.errors import EdgeNavError

POWER_KINDS = ("jetson", "rpi5")
INA3221_GLOB = "/sys/bus/i2c/drivers/ina3221*/*"
#: Rails that carry the whole module's input power, preferred over a sum of rails.
INPUT_RAILS = ("VDD_IN", "POM_5V_IN")

_TEGRASTATS_RAIL = re.compile(r"\b((?:VDD|VIN|POM)_[A-Z0-9_]+) (\d+)(?:mW)?/(\d+)(?:mW)?")
_PMIC_LINE = re.compile(r"^\s*(\S+)_([AV])\s+(?:current|volt)\(\d+\)=([-+0-9.eE]+)[AV]\s*$")
_GREP_LINE = re.compile(r"^(.*/[^/:]+):(.*)$")
_IIO_POWER = re.compile(r"in_power(\d+)_input$")
_HWMON_VOLTAGE = re.compile(r"in([123])_input$")  # in4-6 are shunt voltages, curr4 a sum (kernel docs)


# --------------------------------------------------------------------------------------------
# parsers (pure functions)
# --------------------------------------------------------------------------------------------
def parse_tegrastats(line: str) -> dict[str, float]:
    """One ``tegrastats`` line -> ``{rail: watts}`` (the instantaneous value, not the running average)."""
    return {name: int(now) / 1000 for name, now, _average in _TEGRASTATS_RAIL.findall(line)}


def parse_ina3221_sysfs(files: Mapping[str, str]) -> dict[str, float]:
    """``{path: content}`` of INA3221 sysfs files -> ``{rail: watts}``.

    Understands the iio layout (``in_powerN_input`` mW, named by ``rail_name_N``) and the hwmon layout
    (``inN_input`` mV x ``currN_input`` mA for N = 1, 2, 3, named by ``inN_label``); channels labelled
    ``NC`` (not connected) are left out.
    """
    rails: dict[str, float] = {}
    values = {path: text.strip() for path, text in files.items()}
    for path, text in sorted(values.items()):
        folder, name = path.rsplit("/", 1) if "/" in path else ("", path)
        if match := _IIO_POWER.match(name):
            channel = match.group(1)
            label = values.get(f"{folder}/rail_name_{channel}", f"{folder}:power{channel}")
            rails[label] = float(text) / 1000
        elif (match := _HWMON_VOLTAGE.match(name)) and f"{folder}/curr{match.group(1)}_input" in values:
            channel = match.group(1)
            label = values.get(f"{folder}/in{channel}_label", f"{folder}:in{channel}")
            current_ma = float(values[f"{folder}/curr{channel}_input"])
            rails[label] = float(text) * current_ma / 1e6
    return {label: watts for label, watts in rails.items() if label.upper() != "NC"}


def parse_grep_dump(text: str) -> dict[str, str]:
    """``grep -r . DIR`` output (``path:content`` lines) -> ``{path: content}``, as the sysfs reader sees it."""
    files = {}
    for line in text.splitlines():
        # The path ends at the first ":" after its last "/" (folders such as iio:device0 hold one too).
        if not line.startswith("#") and (match := _GREP_LINE.match(line.strip())):
            files[match.group(1)] = match.group(2)
    return files


def parse_pmic_read_adc(text: str) -> dict[str, float]:
    """``vcgencmd pmic_read_adc`` output -> ``{rail: watts}`` for each rail with both a current and a voltage."""
    amps, volts = {}, {}
    for line in text.splitlines():
        if match := _PMIC_LINE.match(line):
            rail, unit, value = match.groups()
            (amps if unit == "A" else volts)[rail] = float(value)
    return {rail: volts[rail] * amps[rail] for rail in amps if rail in volts}


def total_power_w(rails: Mapping[str, float]) -> float:
    """The module input rail if there is one, else the sum of the rails."""
    for name in INPUT_RAILS:
        if name in rails:
            return float(rails[name])
    return float(sum(rails.values()))


# --------------------------------------------------------------------------------------------
# readers
# --------------------------------------------------------------------------------------------
class PowerReader(Protocol):
    """Something that says the device's power now."""

    name: str
    poll_interval_s: float  # how often sampling it makes sense (and costs little)

    def read_w(self) -> float: ...

    def close(self) -> None: ...


class JetsonSysfsReader:
    """The INA3221 through sysfs (reads a few small files per sample)."""

    name = "jetson-ina3221-sysfs"
    poll_interval_s = 0.05  # the INA3221 itself updates about once a second (update_interval, ms)

    def __init__(self, root_glob: str = INA3221_GLOB) -> None:
        patterns = ("iio:device*/in_power*_input", "iio:device*/rail_name_*", "hwmon/hwmon*/in*_input",
                    "hwmon/hwmon*/curr*_input", "hwmon/hwmon*/in*_label")  # fmt: skip
        self.paths = sorted({p for pattern in patterns for p in glob.glob(f"{root_glob}/{pattern}")})
        self.rails = parse_ina3221_sysfs(self._read()) if self.paths else {}

    def _read(self) -> dict[str, str]:
        files = {}
        for path in self.paths:
            try:
                files[path] = Path(path).read_text()
            except OSError:
                continue
        return files

    def read_w(self) -> float:
        return total_power_w(parse_ina3221_sysfs(self._read()))

    def close(self) -> None:
        pass


class TegrastatsReader:
    """``tegrastats --interval MS`` in a subprocess; :meth:`read_w` gives its latest line's power."""

    name = "jetson-tegrastats"

    def __init__(self, interval_ms: int = 100, executable: str = "tegrastats") -> None:
        self.poll_interval_s = interval_ms / 1000
        self.process = subprocess.Popen(
            [executable, "--interval", str(interval_ms)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
        )
        self.latest: float | None = None
        self.ready = threading.Event()
        self.thread = threading.Thread(target=self._follow, daemon=True)
        self.thread.start()
        if not self.ready.wait(timeout=max(3.0, 5 * interval_ms / 1000)):
            self.close()
            raise EdgeNavError("tegrastats printed no power rails (VDD_IN ...); run on a Jetson, as root if needed")

    def _follow(self) -> None:
        for line in self.process.stdout:  # type: ignore[union-attr]
            rails = parse_tegrastats(line)
            if rails:
                self.latest = total_power_w(rails)
                self.ready.set()

    def read_w(self) -> float:
        assert self.latest is not None
        return self.latest

    def close(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=2)
            except subprocess.TimeoutExpired:
                self.process.kill()


class RaspberryPi5Reader:
    """``vcgencmd pmic_read_adc`` once per sample (about 10 ms a call)."""

    name = "rpi5-pmic"
    poll_interval_s = 0.25  # each sample starts a vcgencmd process: sample sparingly, not to load the CPU

    def __init__(self, executable: str = "vcgencmd") -> None:
        self.executable = executable
        self.rails = parse_pmic_read_adc(self._run())
        if not self.rails:
            raise EdgeNavError(
                "vcgencmd pmic_read_adc gave no rail currents and voltages; this needs a Raspberry Pi 5 "
                "with current firmware (sudo rpi-eeprom-update, apt upgrade)"
            )

    def _run(self) -> str:
        result = subprocess.run([self.executable, "pmic_read_adc"], capture_output=True, text=True, timeout=5)
        return result.stdout

    def read_w(self) -> float:
        return total_power_w(parse_pmic_read_adc(self._run()))

    def close(self) -> None:
        pass


def open_power_reader(kind: str) -> PowerReader:
    """A reader for ``jetson`` or ``rpi5``; an :class:`EdgeNavError` (one line) where there is none."""
    if kind == "jetson":
        sysfs = JetsonSysfsReader()
        if sysfs.rails:
            return sysfs
        if shutil.which("tegrastats"):
            return TegrastatsReader()
        raise EdgeNavError(
            f"--power jetson: no INA3221 power files under {INA3221_GLOB} and no tegrastats on PATH; "
            "run on a Jetson (as root if the files are not readable), or leave out --power"
        )
    if kind == "rpi5":
        if not shutil.which("vcgencmd"):
            raise EdgeNavError(
                "--power rpi5: vcgencmd not found; run on a Raspberry Pi 5 (Raspberry Pi OS), or leave out --power"
            )
        return RaspberryPi5Reader()
    raise EdgeNavError(f"unknown power reader {kind!r}; use one of {', '.join(POWER_KINDS)}")


class PowerSampler:
    """Polls ``reader`` every ``interval_s`` (default: the reader's ``poll_interval_s``) in a background
    thread between :meth:`start` and :meth:`stop`.

    >>> with PowerSampler(reader) as sampler:
    ...     run_the_benchmark()
    >>> energy_mj = sampler.mean_w * latency_ms   # W x ms = mJ
    """

    def __init__(self, reader: PowerReader, interval_s: float | None = None) -> None:
        self.reader = reader
        self.interval_s = interval_s if interval_s is not None else getattr(reader, "poll_interval_s", 0.1)
        self.samples: list[float] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    def _poll(self) -> None:
        while not self._stop.is_set():
            try:
                self.samples.append(self.reader.read_w())
            except Exception as error:  # surfaced by stop()
                self._error = error
                return
            self._stop.wait(self.interval_s)

    def start(self) -> PowerSampler:
        self.samples, self._error = [], None
        self._stop.clear()
        self._thread = threading.Thread(target=self._poll, name="power-sampler", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> float:
        """Stop polling; the mean power in watts."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if self._error is not None:
            raise EdgeNavError(f"power reader {self.reader.name} failed: {self._error}") from self._error
        if not self.samples:
            self.samples.append(self.reader.read_w())
        return self.mean_w

    @property
    def mean_w(self) -> float:
        return sum(self.samples) / len(self.samples) if self.samples else float("nan")

    def __enter__(self) -> PowerSampler:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def idle_power_w(reader: PowerReader, seconds: float = 5.0) -> float:
    """Mean power over ``seconds`` of doing nothing (the baseline under the benchmark's power)."""
    with PowerSampler(reader) as sampler:
        time.sleep(seconds)
    return sampler.mean_w
