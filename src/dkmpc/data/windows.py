"""Training windows ``(x_k, u_k..u_{k+L-1}, x_{k+1}..x_{k+L})`` and the split by whole flight.

Windows never cross a flight boundary. They are stored as the flights'
concatenated samples plus one start index per window, so a training loop can
gather a batch (:meth:`Windows.batch`) without materialising all windows;
:attr:`Windows.s` and :attr:`Windows.u` materialise (and cache) them all.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from dkmpc.data.flight import Flight, FlightSet
from dkmpc.errors import ConfigError, DataFormatError
from dkmpc.state import NU, model_state_names


def model_states(flight: Flight, rotor_states: bool) -> np.ndarray:
    """``(T, 12)`` states, or ``(T, 16)`` = ``[x, measured rotor speeds (rad/s)]`` when ``rotor_states``.

    Raises:
        DataFormatError: ``rotor_states`` and the flight has no measured rotor speeds.
    """
    if not rotor_states:
        return flight.x
    if flight.rotor_speeds is None:
        raise DataFormatError(
            f"{flight.meta.get('name', 'a flight')} has no measured rotor speeds; "
            "rotor_states needs them (use rotor_states=False)"
        )
    return np.concatenate([flight.x, flight.rotor_speeds], axis=1)


@dataclass
class Windows:
    """All windows of length ``L`` over a flight set.

    Attributes:
        states: ``(S, ds)`` concatenated model states of every flight (physical units).
        inputs: ``(S, 4)`` concatenated commanded inputs [rad/s].
        index: ``(N,)`` row in ``states`` where each window starts.
        flight: ``(N,)`` flight index (in the source set) of each window.
        start: ``(N,)`` start sample of each window inside its flight.
        length: ``L`` (steps per window).
        rotor_states: whether ``ds`` = 16 (``x`` then measured rotor speeds).
    """

    states: np.ndarray
    inputs: np.ndarray
    index: np.ndarray
    flight: np.ndarray
    start: np.ndarray
    length: int
    rotor_states: bool = False

    def __len__(self) -> int:
        return int(self.index.size)

    @property
    def state_names(self) -> tuple[str, ...]:
        return model_state_names(self.rotor_states)

    def batch(self, which: np.ndarray | slice) -> tuple[np.ndarray, np.ndarray]:
        """Gather windows ``which`` (indices or slice into ``0..N-1``).

        Returns:
            ``s (B, L+1, ds)`` states ``x_k..x_{k+L}`` and ``u (B, L, 4)`` inputs ``u_k..u_{k+L-1}``.
        """
        idx = self.index[which]
        rows = idx[:, None] + np.arange(self.length + 1)
        return self.states[rows], self.inputs[rows[:, :-1]]

    @cached_property
    def s(self) -> np.ndarray:
        """``(N, L+1, ds)`` every window's states (materialised once)."""
        return self.batch(slice(None))[0]

    @cached_property
    def u(self) -> np.ndarray:
        """``(N, L, 4)`` every window's inputs (materialised once)."""
        return self.batch(slice(None))[1]


def make_windows(fs: FlightSet, length: int, *, rotor_states: bool = False, stride: int = 1) -> Windows:
    """Cut every flight into windows of ``length`` steps, starting every ``stride`` samples.

    A flight of ``T`` samples gives ``ceil((T - L) / stride)`` windows (``T - L``
    for stride 1), starts ``0, stride, ...`` up to ``T - L - 1``.

    Args:
        fs: the flights (e.g. one split).
        length: ``L >= 1``.
        rotor_states: 16-state windows (needs measured rotor speeds in every flight).
        stride: step between window starts, ``>= 1``.

    Raises:
        ConfigError: ``length`` or ``stride`` < 1.
        DataFormatError: no flight is long enough, or rotor speeds are missing.
    """
    if int(length) != length or length < 1:
        raise ConfigError(f"window length = {length}; expected an integer >= 1")
    if int(stride) != stride or stride < 1:
        raise ConfigError(f"window stride = {stride}; expected an integer >= 1")
    length, stride = int(length), int(stride)
    states = [model_states(f, rotor_states) for f in fs]
    lengths = np.array([s.shape[0] for s in states], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]) if lengths.size else lengths
    counts = np.where(lengths > length, (lengths - length + stride - 1) // stride, 0)
    if counts.sum() == 0:
        longest = int(lengths.max()) if lengths.size else 0
        raise DataFormatError(
            f"no window of length {length}: the longest of {len(fs)} flights has {longest} samples; "
            f"expected more than {length}"
        )
    flight = np.repeat(np.arange(lengths.size), counts)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    start = (np.arange(counts.sum()) - np.repeat(first, counts)) * stride
    ds = states[0].shape[1]
    return Windows(
        states=np.concatenate(states) if states else np.empty((0, ds)),
        inputs=np.concatenate([f.u for f in fs]).reshape(-1, NU),
        index=offsets[flight] + start,
        flight=flight,
        start=start,
        length=length,
        rotor_states=rotor_states,
    )


#: Flight meta key naming the log a flight was cut from (:mod:`dkmpc.data.cleanup` writes it, with the
#: log's path under ``"source"``): the segments of one log are one group and stay in one split.
SOURCE_LOG_KEY = "log"
#: How :func:`split_flights` chooses the held-out logs.
SPLIT_RULES = ("random", "speed", "time")


def flight_groups(fs: FlightSet) -> list[list[int]]:
    """Flight indices grouped by their source log, groups in order of first appearance.

    Flights whose meta names a log (:data:`SOURCE_LOG_KEY`, with its ``"source"`` path) are grouped by
    ``(source, log)``; a flight that names none is a group of its own (simulated sets, Pelican files).
    """
    groups: dict[object, list[int]] = {}
    for i, f in enumerate(fs):
        log = f.meta.get(SOURCE_LOG_KEY)
        key = ("log", str(f.meta.get("source", "")), str(log)) if log is not None else ("flight", i)
        groups.setdefault(key, []).append(i)
    return list(groups.values())


def peak_speed(fs: FlightSet, flights: list[int]) -> float:
    """The largest speed ``|v|`` [m/s] the flights at indices ``flights`` reach."""
    return max(float(np.max(np.linalg.norm(fs[i].x[:, 6:9], axis=1))) for i in flights)


def _check_fractions(val_fraction: float, test_fraction: float) -> None:
    for name, v in (("val_fraction", val_fraction), ("test_fraction", test_fraction)):
        if not 0.0 <= v < 1.0:
            raise ConfigError(f"{name} = {v}; expected a value in [0, 1)")
    if val_fraction + test_fraction >= 1.0:
        raise ConfigError(f"val_fraction + test_fraction = {val_fraction + test_fraction}; expected < 1")


def _counts(n: int, val_fraction: float, test_fraction: float, what: str) -> tuple[int, int]:
    """Validation and test group counts: ``round(fraction * n)``, at least one each, training at least one."""
    n_val = max(1, round(val_fraction * n)) if val_fraction > 0 else 0
    n_test = max(1, round(test_fraction * n)) if test_fraction > 0 else 0
    need = 1 + (n_val > 0) + (n_test > 0)
    if n < need:
        raise DataFormatError(
            f"cannot split {what} into train/validation/test by whole {what.split()[-1].rstrip('s')}; "
            f"need at least {need} (convert more logs, or set val_fraction/test_fraction to 0)"
        )
    while n - n_val - n_test < 1:  # many small fractions rounded up: shrink the larger held-out split
        if n_val >= n_test and n_val > 1:
            n_val -= 1
        else:
            n_test -= 1
    return n_val, n_test


def _what(fs: FlightSet, groups: list[list[int]]) -> str:
    n = len(fs)
    if len(groups) == n:
        return f"{n} flight{'s' if n != 1 else ''}" if not any(SOURCE_LOG_KEY in f.meta for f in fs) else f"{n} logs"
    return f"{n} flights of {len(groups)} logs"


def _parts(fs: FlightSet, groups: list[list[int]], order: dict[str, list[int]], meta: dict) -> tuple:
    out = {}
    for name in ("train", "val", "test"):
        idx = np.sort(np.array([i for g in order[name] for i in groups[g]], dtype=np.int64))
        sub = fs.subset(idx)
        logs = sorted({str(fs[int(i)].meta[SOURCE_LOG_KEY]) for i in idx if SOURCE_LOG_KEY in fs[int(i)].meta})
        sub.meta.update({"split": name, **meta, "flight_indices": [int(i) for i in idx]})
        if logs:
            sub.meta["split_logs"] = logs
        out[name] = sub
    return out["train"], out["val"], out["test"]


def split_by_flight(
    fs: FlightSet, val_fraction: float = 0.15, test_fraction: float = 0.15, seed: int = 0
) -> tuple[FlightSet, FlightSet, FlightSet]:
    """Split whole flights into train / validation / test, seeded, keeping the segments of one log together.

    The groups of :func:`flight_groups` (one per source log; one per flight where the flights name
    none) are permuted with ``seed``; each split with a positive fraction gets ``round(fraction *
    groups)`` of them, at least one; training keeps the rest (at least one). With one flight per group
    this is exactly the split by flight of earlier versions (simulated sets keep their splits).
    Flights keep their order inside each split; each split's meta records ``split``, ``split_seed``,
    ``flight_indices`` and, for logs, ``split_logs``.

    Raises:
        ConfigError: a fraction outside [0, 1) or fractions summing to >= 1.
        DataFormatError: too few logs (flights) for every requested split to be non-empty.
    """
    _check_fractions(val_fraction, test_fraction)
    groups = flight_groups(fs)
    n_val, n_test = _counts(len(groups), val_fraction, test_fraction, _what(fs, groups))
    perm = [int(g) for g in np.random.default_rng(seed).permutation(len(groups))]
    order = {"val": perm[:n_val], "test": perm[n_val : n_val + n_test], "train": perm[n_val + n_test :]}
    return _parts(fs, groups, order, {"split_rule": "random", "split_seed": seed})


def split_by_speed(
    fs: FlightSet, val_fraction: float = 0.15, test_fraction: float = 0.3, seed: int = 0
) -> tuple[FlightSet, FlightSet, FlightSet]:
    """Train on the slower logs, test on the faster ones: the generalisation check of a model.

    Groups (:func:`flight_groups`) are ordered by their :func:`peak_speed`; the fastest
    ``round(test_fraction * groups)`` (at least one) are the test split, and the validation split is
    drawn with ``seed`` from the others. Each split's meta records what :func:`split_by_flight`'s
    does (``split_rule`` ``"speed"``) and ``split_peak_speed_m_s``, the peak speed of each split.

    Raises:
        ConfigError, DataFormatError: as :func:`split_by_flight`.
    """
    _check_fractions(val_fraction, test_fraction)
    groups = flight_groups(fs)
    n_val, n_test = _counts(len(groups), val_fraction, test_fraction, _what(fs, groups))
    peaks = [peak_speed(fs, g) for g in groups]
    by_speed = [int(g) for g in np.argsort(peaks, kind="stable")]
    slow = by_speed[: len(groups) - n_test]
    pick = [slow[int(i)] for i in np.random.default_rng(seed).permutation(len(slow))]
    order = {"test": by_speed[len(slow) :], "val": pick[:n_val], "train": pick[n_val:]}
    peak = {k: round(max(peaks[g] for g in v), 4) if v else None for k, v in order.items()}
    return _parts(fs, groups, order, {"split_rule": "speed", "split_seed": seed, "split_peak_speed_m_s": peak})


def split_by_time(
    fs: FlightSet, val_fraction: float = 0.15, test_fraction: float = 0.15
) -> tuple[FlightSet, FlightSet, FlightSet]:
    """Hold out the end of every flight: for a set of one long log (or a few), where whole logs cannot be held out.

    Each flight is cut in time into consecutive blocks: the first ``1 - val_fraction - test_fraction``
    of its samples train, the next ``val_fraction`` validate, the last ``test_fraction`` test (the
    later flight is judged on its own future, never on samples the model saw). Each split's meta
    records ``split_rule`` ``"time"`` and ``split_blocks``: ``[flight, start, stop]`` sample ranges of
    the set (:func:`blocks_subset` rebuilds a split from them); ``flight_indices`` is empty.

    Raises:
        ConfigError: a fraction outside [0, 1) or fractions summing to >= 1.
        DataFormatError: a flight too short for a block of at least 2 samples in every split asked for.
    """
    _check_fractions(val_fraction, test_fraction)
    blocks: dict[str, list[list[int]]] = {"train": [], "val": [], "test": []}
    for i, f in enumerate(fs):
        n = len(f)
        n_test = round(test_fraction * n)
        n_val = round(val_fraction * n)
        n_train = n - n_val - n_test
        if min([n_train, *(k for k in (n_val, n_test) if k)]) < 2 or (test_fraction > 0 and n_test < 2):
            raise DataFormatError(
                f"flight {i + 1} ({f.meta.get('name', 'unnamed')}) has {n} samples: too short to cut into "
                "train/validation/test blocks in time"
            )
        blocks["train"].append([i, 0, n_train])
        if n_val:
            blocks["val"].append([i, n_train, n_train + n_val])
        if n_test:
            blocks["test"].append([i, n - n_test, n])
    out = []
    for name in ("train", "val", "test"):
        sub = blocks_subset(fs, blocks[name])
        sub.meta.update({"split": name, "split_rule": "time", "flight_indices": [], "split_blocks": blocks[name]})
        out.append(sub)
    return out[0], out[1], out[2]


def blocks_subset(fs: FlightSet, blocks: list[list[int]]) -> FlightSet:
    """The flights cut from ``fs`` by ``[flight, start, stop]`` sample ranges (:func:`split_by_time`'s)."""
    flights = []
    for i, a, b in blocks:
        f = fs[int(i)]
        sl = slice(int(a), int(b))
        meta = {**f.meta, "name": f"{f.meta.get('name', f'flight {int(i) + 1}')} [{int(a)}:{int(b)}]"}
        rs = None if f.rotor_speeds is None else f.rotor_speeds[sl]
        flights.append(Flight(f.t_s[sl], f.x[sl], f.u[sl], rs, meta))
    return FlightSet(flights, dict(fs.meta))


def split_flights(
    fs: FlightSet, rule: str = "random", val_fraction: float = 0.15, test_fraction: float = 0.15, seed: int = 0
) -> tuple[FlightSet, FlightSet, FlightSet]:
    """:func:`split_by_flight` (``rule="random"``), :func:`split_by_speed` (``"speed"``) or
    :func:`split_by_time` (``"time"``: the end of every flight held out).

    Raises:
        ConfigError: an unknown rule (and as those two).
    """
    if rule == "random":
        return split_by_flight(fs, val_fraction, test_fraction, seed)
    if rule == "speed":
        return split_by_speed(fs, val_fraction, test_fraction, seed)
    if rule == "time":
        return split_by_time(fs, val_fraction, test_fraction)
    raise ConfigError(f"split rule {rule!r}; expected one of {list(SPLIT_RULES)}")
