"""The flight-MCU target of ``dkmpc export --target cortex-m4f``: the STM32F405 of the Crazyflie 2.x.

The same export folder (:func:`dkmpc.export.c_export.export_c`) builds for the
chip in single precision: ``dk_real`` and DAQP's ``c_float`` are ``float``
(``-DDAQP_SINGLE_PRECISION``, unsuffixed constants float too and a double
that slips in a warning), cross-built with ``arm-none-eabi-gcc`` and newlib
for the Cortex-M4F (hard float, FPv4-SP) by ``Makefile.mcu``, which the
export writes beside the host Makefile with the harness in ``mcu/``:

    mcu/startup.c, mcu_support.h   vector table, reset (.data, .bss, FPU on), semihosting, the heap (_sbrk)
    mcu/stm32f405.ld               1 MB flash, 128 KB SRAM (the 64 KB CCM left free), 16 KB stack at the top
    mcu/mcu_main.c                 the replay harness: recorded steps in, commands and SysTick ticks out
    mcu/daqp_trim.c                stubs of the DAQP features the controller's QP never uses (flash)
    Makefile.mcu                   ``make -f Makefile.mcu``: dkmpc_mcu.elf

``--verify`` runs the ELF in QEMU (``qemu-system-arm -M netduinoplus2``, an
STM32F405 board, ``-icount shift=0``, semihosting for the files) on the
recorded flights of :data:`dkmpc.export.verify.VERIFY_SCENARIOS` and
compares its commands with the double-precision Python pilot's.

Measured: flash (``.isr_vector``, ``.text``, ``.ARM.exidx`` and the image of
``.data``, from ``arm-none-eabi-size -A``); RAM (``.data`` + ``.bss`` + the
heap DAQP's set-up took + the stack's high-water mark, the 16 KB stack region
painted before the run and scanned after); the instructions of each step,
from SysTick (:func:`instructions`).
"""

from __future__ import annotations

import shutil
import struct
import subprocess
import tempfile
from importlib import resources
from pathlib import Path

import numpy as np

from dkmpc.export.daqp_source import ExportError
from dkmpc.export.verify import run_make
from dkmpc.fileio import write_text

#: ``dkmpc export --target``: the host (double, the Makefile's build) or the flight MCU.
TARGETS = ("host", "cortex-m4f")
MCU_TARGET = "cortex-m4f"
#: The programs the MCU target needs, and the Debian packages that hold them (``make mcu-tools``).
MCU_TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-size", "qemu-system-arm")
MCU_PACKAGES = ("gcc-arm-none-eabi", "libnewlib-arm-none-eabi", "qemu-system-arm")
#: The harness sources (``csrc/mcu/``), copied into ``mcu/`` of the export.
MCU_SOURCES = ("startup.c", "mcu_support.h", "mcu_main.c", "daqp_trim.c", "stm32f405.ld")
#: What the MCU target adds to an export folder (for :func:`dkmpc.cli.outputs.claim_output`).
MCU_PATTERNS = ("Makefile.mcu", "mcu/*.c", "mcu/*.h", "mcu/*.ld")
#: DAQP's sources the MCU build leaves out (``mcu/daqp_trim.c`` stands in for them).
DAQP_LEFT_OUT = ("eq_elim.c", "bnb.c", "hierarchical.c", "daqp_prox.c", "avi.c", "presolve.c")
ELF = "dkmpc_mcu.elf"
#: The harness's exit statuses (``mcu/mcu_main.c``, ``mcu/startup.c``).
HARNESS_EXIT = {
    2: "it could not open its files over semihosting",
    3: "the steps' file is not for this build (magic, version or horizon)",
    4: "dkmpc_init failed",
    5: "the steps' file ended early",
    99: "a fault (hard, memory, bus or usage)",
}
QEMU_MACHINE = "netduinoplus2"
#: The replay files' magic ("DKMC") and version (``mcu/mcu_main.c``).
MAGIC, VERSION = 0x434D4B44, 1
#: The largest command difference (relative to the command range) the float build may show against the
#: double-precision Python pilot.
MAX_REL_DIFF_MCU = 1e-3
#: The goals of the target (issue 25): flash, RAM, median instructions per step.
FLASH_GOAL_BYTES, RAM_GOAL_BYTES, STEP_GOAL_INSTRUCTIONS = 256 * 1024, 96 * 1024, 150_000

#: The compiler's flags for the Cortex-M4F (``ARCH`` in ``Makefile.mcu``).
ARCH_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16")


MCU_MAKEFILE = f"""\
# The STM32F405 (Crazyflie 2.x flight MCU: Cortex-M4F) build of the exported controller, in single precision.
# Needs arm-none-eabi-gcc and newlib (Debian: gcc-arm-none-eabi libnewlib-arm-none-eabi). make -f Makefile.mcu
CC = arm-none-eabi-gcc
SIZE = arm-none-eabi-size
ARCH = {" ".join(ARCH_FLAGS)}
# float throughout (dk_real and DAQP's c_float); unsuffixed constants are float too
PREC = -DDAQP_SINGLE_PRECISION -fsingle-precision-constant
SECTIONS = -ffunction-sections -fdata-sections
# -Werror=double-promotion: a double in the step would run in software (a float passed to sin, say)
CFLAGS = -std=c99 -O2 -ffp-contract=fast -fno-math-errno $(ARCH) $(PREC) $(SECTIONS) -Wall -Werror=double-promotion \\
\t-Wno-aggressive-loop-optimizations
# DAQP as its Python package is compiled, but for size (the flash holds the weights)
DAQP_FLAGS = -std=c99 -Os -fassociative-math -fno-signed-zeros -fno-trapping-math -fno-math-errno $(ARCH) $(PREC) \\
\t$(SECTIONS)
LDFLAGS = $(ARCH) -nostartfiles -T mcu/stm32f405.ld --specs=nano.specs --specs=nosys.specs -Wl,--gc-sections \\
\t-Wl,-Map=mcu/build/dkmpc_mcu.map
B = mcu/build
# DAQP without the features the controller's QP never uses (mcu/daqp_trim.c)
DAQP_OUT = {" ".join("daqp/src/" + f for f in DAQP_LEFT_OUT)}
DAQP_SRC = $(filter-out $(DAQP_OUT),$(wildcard daqp/src/*.c))
OBJ = $(B)/dkmpc_controller.o $(B)/dkmpc_data.o $(B)/startup.o $(B)/mcu_main.o $(B)/daqp_trim.o \\
\t$(patsubst daqp/src/%.c,$(B)/daqp_%.o,$(DAQP_SRC))
INC = -I. -Idaqp/include -Imcu

all: {ELF}

$(B):
\tmkdir -p $(B)

$(B)/daqp_%.o: daqp/src/%.c | $(B)
\t$(CC) $(DAQP_FLAGS) -Idaqp/include -c $< -o $@

$(B)/daqp_trim.o: mcu/daqp_trim.c | $(B)
\t$(CC) $(DAQP_FLAGS) -Idaqp/include -c $< -o $@

$(B)/%.o: %.c dkmpc_params.h dkmpc_controller.h | $(B)
\t$(CC) $(CFLAGS) $(INC) -c $< -o $@

$(B)/%.o: mcu/%.c mcu/mcu_support.h dkmpc_params.h dkmpc_controller.h | $(B)
\t$(CC) $(CFLAGS) $(INC) -c $< -o $@

{ELF}: $(OBJ) mcu/stm32f405.ld
\t$(CC) $(LDFLAGS) $(OBJ) -lm -o $@

size: {ELF}
\t$(SIZE) -A {ELF}

clean:
\trm -rf $(B) {ELF}

.PHONY: all size clean
"""


def missing_tools() -> list[str]:
    """What the MCU target needs and this machine lacks: the programs of :data:`MCU_TOOLS` and ``make`` not on
    the path, and ``newlib`` where the compiler finds no C library for the Cortex-M4F."""
    missing = [t for t in (*MCU_TOOLS, "make") if shutil.which(t) is None]
    if "arm-none-eabi-gcc" not in missing:
        cmd = ["arm-none-eabi-gcc", *ARCH_FLAGS, "-print-file-name=libc_nano.a"]
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        if run.returncode != 0 or not Path(run.stdout.strip()).is_absolute():
            missing.append("newlib")
    return missing


def _need_tools(what: str, tools: tuple[str, ...]) -> None:
    missing = [t for t in tools if shutil.which(t) is None]
    if missing:
        raise ExportError(
            f"{what} needs {', '.join(missing)}; install the Debian packages {' '.join(MCU_PACKAGES)} "
            "(make mcu-tools in the dkmpc repository)"
        )


def write_mcu_files(out_dir: str | Path) -> list[str]:
    """Write the MCU harness (``mcu/``) and ``Makefile.mcu`` into an export folder; returns them (relative)."""
    out = Path(out_dir)
    (out / "mcu").mkdir(parents=True, exist_ok=True)
    src = resources.files("dkmpc.export") / "csrc" / "mcu"
    files = []
    for name in MCU_SOURCES:
        write_text(out / "mcu" / name, (src / name).read_text())
        files.append(f"mcu/{name}")
    write_text(out / "Makefile.mcu", MCU_MAKEFILE)
    files.append("Makefile.mcu")
    return files


def build_mcu(out_dir: str | Path, timeout_s: float = 600.0) -> Path:
    """``make -f Makefile.mcu`` in an export folder; returns the ELF.

    Raises:
        ExportError: no cross compiler or make, or the build failed (its last lines in the message).
    """
    _need_tools("the cortex-m4f build", ("arm-none-eabi-gcc", "make"))
    if "newlib" in missing_tools():
        raise ExportError(
            "the cortex-m4f build needs newlib for the Cortex-M4F; install the Debian package "
            "libnewlib-arm-none-eabi (make mcu-tools in the dkmpc repository)"
        )
    out = Path(out_dir)
    cmd = ["make", "-C", str(out), "-f", "Makefile.mcu", "-j", "2", ELF]
    run_make(cmd, f"the cortex-m4f build in {out}", timeout_s)
    return out / ELF


def elf_sizes(elf: str | Path) -> dict[str, int]:
    """Flash and static RAM of the ELF [bytes], from ``arm-none-eabi-size -A``.

    Returns:
        ``flash_bytes`` (vector table, code, constants, unwind table, the image of ``.data``) and
        ``static_ram_bytes`` (``.data`` + ``.bss``).
    """
    _need_tools("reading the ELF's sizes", ("arm-none-eabi-size",))
    run = subprocess.run(["arm-none-eabi-size", "-A", str(elf)], capture_output=True, text=True, timeout=60)
    if run.returncode != 0:
        raise ExportError(f"arm-none-eabi-size could not read {elf}: {run.stderr.strip()}")
    sec = {}
    for line in run.stdout.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0].startswith(".") and parts[1].isdigit():
            sec[parts[0]] = int(parts[1])
    flash = sum(sec.get(s, 0) for s in (".isr_vector", ".text", ".ARM.exidx", ".data"))
    return {"flash_bytes": flash, "static_ram_bytes": sec.get(".data", 0) + sec.get(".bss", 0)}


def replay_input(xs: np.ndarray, refs: np.ndarray) -> bytes:
    """The harness's input file: a header, then each step's state ``xs (T, 12)`` and window
    ``refs (T, H+1, 12)`` as float32 (``mcu/mcu_main.c``)."""
    T, H = xs.shape[0], refs.shape[1] - 1
    rows = np.concatenate([xs.reshape(T, -1), refs.reshape(T, -1)], axis=1).astype("<f4")
    return struct.pack("<4i", MAGIC, VERSION, T, H) + rows.tobytes()


_RECORD = np.dtype([("u", "<f4", (4,)), ("status", "<i4"), ("iterations", "<i4"), ("ticks", "<u4")])
_TAIL = 9


def read_replay_output(data: bytes, steps: int) -> dict:
    """The harness's output file of ``steps`` steps: ``init_flag``, ``state_bytes`` (sizeof(dkmpc_t)),
    ``u (T, 4)`` [rad/s], ``status (T,)``, ``iterations (T,)``, ``ticks (T,)`` and the tail (calibration,
    stack and heap, :func:`instructions`).

    Raises:
        ExportError: a file of another size or magic (the harness stopped early).
    """
    want = 16 + steps * _RECORD.itemsize + 4 * _TAIL
    head = struct.unpack("<4i", data[:16]) if len(data) >= 16 else (0, 0, 0, 0)
    if head[0] != MAGIC or head[1] != VERSION:
        raise ExportError("the cortex-m4f replay wrote no valid output (the harness stopped before the steps)")
    if head[2] < 0:
        raise ExportError(f"the cortex-m4f controller's set-up failed (DAQP exit flag {head[2]})")
    if len(data) != want:
        raise ExportError(f"the cortex-m4f replay wrote {len(data)} bytes; expected {want} for {steps} steps")
    rec = np.frombuffer(data[16 : 16 + steps * _RECORD.itemsize], dtype=_RECORD)
    tail = np.frombuffer(data[16 + steps * _RECORD.itemsize :], dtype="<u4").astype(int)
    keys = ("ticks_empty", "ticks_short", "ticks_long", "spin_short", "spin_long", "stack_bytes", "heap_bytes")
    out: dict = {k: int(v) for k, v in zip(keys, tail)}
    out.update(init_flag=head[2], state_bytes=head[3], stack_region_bytes=int(tail[7]), daqp_trimmed_calls=int(tail[8]))
    out.update(u=rec["u"].astype(float), status=rec["status"].copy(), iterations=rec["iterations"].copy())
    out["ticks"] = rec["ticks"].astype(int)
    return out


def instructions(run: dict) -> np.ndarray:
    """The instructions of each step ``(T,)``, from its SysTick ticks.

    Under ``-icount shift=0`` QEMU's virtual clock advances 1 ns per instruction and SysTick counts the
    processor clock, so ticks = instructions x a constant (0.168 for a 168 MHz clock). The harness
    calibrates it on a loop of known length: ``SUBS; BNE`` run ``spin_short`` and ``spin_long`` times
    (2 instructions a turn); the constant is the difference of their ticks over the difference of
    their instructions, and the ticks of reading the counter twice with nothing between
    (``ticks_empty``) are taken off each step's. The resolution is one tick (about 6 instructions).
    """
    per = (run["ticks_long"] - run["ticks_short"]) / (2.0 * (run["spin_long"] - run["spin_short"]))
    if per <= 0:
        raise ExportError("the cortex-m4f replay's SysTick did not count (run QEMU with -icount shift=0)")
    return (np.asarray(run["ticks"], float) - run["ticks_empty"]) / per


def qemu_command(elf: str | Path) -> list[str]:
    """The QEMU command line of a replay (the files in its working folder)."""
    return [
        "qemu-system-arm",
        "-M",
        QEMU_MACHINE,
        "-display",
        "none",
        "-serial",
        "null",
        "-monitor",
        "none",
        "-no-reboot",
        "-icount",
        "shift=0,align=off,sleep=off",
        "-semihosting-config",
        "enable=on,target=native",
        "-kernel",
        str(Path(elf).resolve()),
    ]


def replay_mcu(elf: str | Path, xs: np.ndarray, refs: np.ndarray, timeout_s: float = 600.0) -> dict:
    """Fly ``xs (T, 12)``, ``refs (T, H+1, 12)`` through the ELF in QEMU (:func:`read_replay_output`'s dict).

    Raises:
        ExportError: no QEMU, a harness that failed (its exit status), or a replay past ``timeout_s``.
    """
    _need_tools("the cortex-m4f replay", ("qemu-system-arm",))
    with tempfile.TemporaryDirectory(prefix="dkmpc-mcu-") as tmp:
        Path(tmp, "dkmpc_mcu_in.bin").write_bytes(replay_input(xs, refs))
        try:
            run = subprocess.run(qemu_command(elf), cwd=tmp, capture_output=True, text=True, timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise ExportError(f"the cortex-m4f replay in QEMU ran past {timeout_s:g} s") from None
        if run.returncode != 0:
            lines = (run.stderr or run.stdout).strip().splitlines()
            why = HARNESS_EXIT.get(run.returncode) or (lines[-1] if lines else "see mcu/mcu_main.c")
            raise ExportError(f"the cortex-m4f replay in QEMU exited with status {run.returncode}: {why}")
        out = Path(tmp, "dkmpc_mcu_out.bin")
        data = out.read_bytes() if out.is_file() else b""
    return read_replay_output(data, xs.shape[0])
