"""The one registry of the consensus laws: every algorithm the project flies or simulates, as an object.

A `Law` bundles one algorithm's pure functions and its identity behind one interface, so the numerical
engines, the SITL fleet, the missions and the reports hold a law instead of dispatching on its name:

    law = registry.law("proposed")
    memory = law.init(params, xt0)                  # params: law.params_type
    out = law.decide(params, memory, xt, q)         # StepOut at t: ideal, applied, event, |e|, S, rho, held
    memory = law.advance(params, memory, xt, q, out, dt_s, substeps=..., input_applied=...)
    law.threshold(params, q)                        # the trigger's threshold per follower
    law.internals(memory)                           # (K, dh, G) of the adaptive law, NaN for the baselines

Its identity: `name` (in configurations, records and tables), `title` and `label` (long and short, for
reports, tables and legends), `colour` and `marker` (one per law in every figure), `section` (its parameter
table in mission and scenario files), `kernel` (what the compiled engine, numerics/kernels.py, knows of it),
`role` (the paper's proposed law or a baseline it is compared with) and `paper` (where the paper has it).
Nothing outside `etasmc_sitl/laws/` compares a string to an algorithm name (tests/test_architecture.py): it
asks the law. A fourth law is one more entry of `LAWS` below: its parameter section appears in every
mission and scenario file (`parameter_sections`), its label and colour in every report; a law without a
compiled kernel (`kernel=None`) runs on the numpy engine.

`ALGORITHMS` is the one list of their names, in the order tables and figures show them in: the order of the
paper's claim (each law fires fewer events and holds a lower consensus error than the next). `check(name)`
refuses any other name, listing the accepted ones.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws import baselines, proposed
from etasmc_sitl.laws.proposed import StepOut


def _no_internals(memory: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A law without adaptive gains or observer: NaN in their place, shaped as the proposed law's."""
    lead = memory.started.shape
    n = memory.held.shape[-1]
    return np.full(lead + (3,), np.nan), np.full(lead + (n,), np.nan), np.full(lead, np.nan)


class Role(enum.Enum):
    """What a law is to the study."""

    PROPOSED = "proposed"      # the paper's law: its theorems, observer and adaptive gains are the study's subject
    BASELINE = "baseline"      # a law the proposed one is compared with


class KernelCode(enum.IntEnum):
    """The branches of the compiled engine's loop (numerics/kernels.py): one per kind of law written there."""

    ADAPTIVE_SMC = 0           # adaptive sliding mode with a disturbance observer (the proposed law)
    FIXED_SMC = 1              # sliding mode with fixed gains (Algorithm 37)
    HELD_POWER = 2             # a held power of the consensus term (Algorithm 27)


@dataclass(frozen=True)
class Kernel:
    """What the compiled engine knows of a law: the branch of its loop that runs it, and the names of the
    entries of its parameter vector in order (the law's `params_type.kernel_values()` gives them by name;
    numerics/kernels.py checks at import that its named indices read the same layout)."""

    code: KernelCode
    layout: tuple[str, ...]


@dataclass(frozen=True)
class InPaper:
    """Where the paper has a law: its row in Table 1 (and panel in Fig. 9), counted from 0; its place in the
    paper's claim (0 the best: each law fires fewer events and holds a lower error than the next); whether
    the paper's flight experiment flew it (its Figs. 15-20)."""

    table_row: int
    claimed_rank: int
    flown: bool = False


@dataclass(frozen=True)
class Law:
    name: str                                       # the name in configurations, records and tables
    title: str                                      # long, for report headings and figure titles
    label: str                                      # short, for table cells, legends and axis ticks
    colour: str                                     # matplotlib colour of the law in every figure
    marker: str                                     # matplotlib marker of the law in scatter plots
    params_type: type
    init: Callable[[Any, np.ndarray], Any]          # (params, xt0) -> memory
    decide: Callable[..., StepOut]                  # (params, memory, xt, q) -> StepOut
    advance: Callable[..., Any]                     # (params, memory, xt, q, out, dt_s, *, substeps, input_applied, leader_velocity)
    threshold: Callable[[Any, np.ndarray], np.ndarray]   # (params, q) -> (..., N)
    threshold_symbol: str                           # the threshold's symbol in captions (tau, rho_b, ...)
    role: Role = Role.BASELINE
    section: str = ""                               # its table in mission and scenario files ("": the name); laws
                                                    # of one params_type may share one (a variant of a law)
    kernel: Kernel | None = None                    # None: no compiled kernel, the numpy engine runs it
    paper: InPaper | None = None                    # None: a law the paper does not have
    internals: Callable[[Any], tuple[np.ndarray, np.ndarray, np.ndarray]] = _no_internals
    has_surface: bool = True                        # an integral sliding surface S (8)
    needs_disturbance_bound: bool = False           # its design derives its gains from a stated bound D on |d|
    threshold_follows_state: bool = False           # its threshold is a function of q (else one number per follower)
    # its trigger's knobs read from its section of a flight's mission (a mapping), with a "label": how a study of
    # its trigger names a setting (analysis/sitl_fronts.py); None: no flight study of its trigger
    trigger_knobs: Callable[[Mapping[str, Any]], dict] | None = None

    def __post_init__(self) -> None:
        if not self.section:
            object.__setattr__(self, "section", self.name)

    @property
    def adaptive(self) -> bool:
        """It has adaptive gains and an observer (its internals are not NaN)."""
        return self.internals is not _no_internals

    def step(self, params: Any, memory: Any, xt: np.ndarray, q: np.ndarray, dt_s: float, *,
             substeps: int = 1, leader_velocity: np.ndarray | None = None) -> tuple[StepOut, Any]:
        """One sample: (output at t, memory at t + dt_s); `leader_velocity` for a loop observer."""
        out = self.decide(params, memory, xt, q)
        return out, self.advance(params, memory, xt, q, out, dt_s, substeps=substeps, leader_velocity=leader_velocity)

    def check_params(self, params: Any) -> Any:
        if not isinstance(params, self.params_type):
            raise ConfigError(f"{self.name}: parameters of type {type(params).__name__} given, "
                              f"expected {self.params_type.__name__}")
        return params


def _proposed_knobs(section: Mapping[str, Any]) -> dict:
    """The proposed law's trigger in a mission's [proposed]: its threshold tau (14)-(16) and the slope beta of
    tanh(beta S) (item 7 of the transcription; 1 when the section leaves it out)."""
    tau, beta = float(section["tau"]), float(section.get("beta", 1.0))
    return {"tau": tau, "beta": beta, "label": f"tau {tau:g}, beta {beta:g}"}


def _alg37_knobs(section: Mapping[str, Any]) -> dict:
    """Alg 37's design in a mission's [alg37]: the stated bound D, K1 = k1_factor x D and rho_b = rho_b_fraction
    x (K1 - D) (the paper's rule lambda_min(K1) > D, rho_b < lambda_min(K1) - D), and its tanh slope (10 when
    the section leaves it out)."""
    D, k1f, frac = float(section["disturbance_bound"]), float(section["k1_factor"]), float(section["rho_b_fraction"])
    K1 = k1f * D
    rho_b = frac * (K1 - D)
    return {"alg37_D": D, "alg37_k1_factor": k1f, "alg37_rho_b_fraction": frac, "alg37_K1": K1,
            "alg37_rho_b": rho_b, "alg37_beta": float(section.get("beta", 10.0)),
            "label": f"K1 {K1:.3g}, rho_b {rho_b:.3g}"}


_PROPOSED_LAYOUT = ("tau", "lambda_x", "lambda_y", "lambda_z", "eta", "alpha_0", "alpha_1", "alpha_2", "K0_init",
                    "K1_init", "K2_init", "c1", "c2", "c3", "c4", "alpha_g", "G_init", "tanh", "beta",
                    "observer_eps", "observer_on", "G_gain_floor")

LAWS: dict[str, Law] = {law.name: law for law in (
    Law("proposed", "proposed ET-ASMC", "proposed", "tab:red", "o", proposed.ProposedParams, proposed.init_memory,
        proposed.decide, proposed.advance, proposed.threshold, "tau", role=Role.PROPOSED,
        kernel=Kernel(KernelCode.ADAPTIVE_SMC, _PROPOSED_LAYOUT), paper=InPaper(0, 0, flown=True),
        internals=proposed.internals, trigger_knobs=_proposed_knobs),
    Law("alg37", "Alg 37 (Nair et al.)", "Alg 37", "tab:blue", "s", baselines.Alg37Params, baselines.alg37_init,
        baselines.alg37_decide, baselines.alg37_advance, baselines.alg37_threshold, "rho_b",
        kernel=Kernel(KernelCode.FIXED_SMC, ("eta", "K1", "K2", "rho_b", "tanh", "beta")),
        paper=InPaper(2, 1, flown=True), needs_disturbance_bound=True, trigger_knobs=_alg37_knobs),
    Law("alg27", "Alg 27 (Zhu et al.)", "Alg 27", "tab:green", "^", baselines.Alg27Params, baselines.alg27_init,
        baselines.alg27_decide, baselines.alg27_advance, baselines.alg27_threshold, "eps |q|^alpha",
        kernel=Kernel(KernelCode.HELD_POWER, ("alpha", "gamma", "threshold_factor", "beta")),
        paper=InPaper(1, 2), has_surface=False, threshold_follows_state=True),
)}
ALGORITHMS: tuple[str, ...] = tuple(LAWS)


def check(name: str, what: str = "algorithm") -> str:
    """`name` if it is a known algorithm, else ConfigError naming it and the accepted ones."""
    if name not in LAWS:
        raise ConfigError(f"{what} {name!r}: accepted are {', '.join(ALGORITHMS)}")
    return name


def law(name: str) -> Law:
    return LAWS[check(name)]


def known(name: object) -> Law | None:
    """The law of that name, or None for anything else (a variant's name in a table, a missing value)."""
    return LAWS.get(name) if isinstance(name, str) else None


def title(name: object) -> str:
    """The law's title, or the name itself for anything that is not a law (a variant, an old record)."""
    found = known(name)
    return found.title if found is not None else str(name)


def label(name: object) -> str:
    """The law's short label, or the name itself for anything that is not a law."""
    found = known(name)
    return found.label if found is not None else str(name)


def colour(name: object, default: str = "0.5") -> str:
    """The law's colour, `default` for anything that is not a law."""
    found = known(name)
    return found.colour if found is not None else default


def _one(laws: list[Law], what: str) -> Law:
    if len(laws) != 1:
        raise ConfigError(f"the registry has {len(laws)} {what}: {', '.join(x.name for x in laws) or 'none'}; "
                          "exactly one is expected")
    return laws[0]


def proposed_law() -> Law:
    """The paper's law (role PROPOSED): the one whose theorems, observer and gains the study examines."""
    return _one([x for x in LAWS.values() if x.role is Role.PROPOSED], "proposed laws")


def baselines_of_paper() -> tuple[Law, ...]:
    """The baselines the paper compares with, in ALGORITHMS order."""
    return tuple(x for x in LAWS.values() if x.role is Role.BASELINE and x.paper is not None)


def flight_baseline() -> Law:
    """The baseline the paper's flight experiment flies against the proposed law (flight comparisons are
    against it)."""
    return _one([x for x in LAWS.values() if x.role is Role.BASELINE and x.paper is not None and x.paper.flown],
                "baselines flown in the paper")


def in_paper_order(names) -> list[str]:
    """`names` in the paper's Table 1 / Fig. 9 order, then the others as given."""
    names = list(names)
    inside = sorted((n for n in names if (k := known(n)) is not None and k.paper is not None),
                    key=lambda n: LAWS[n].paper.table_row)
    return inside + [n for n in names if n not in inside]


def in_registry_order(names) -> list[str]:
    """`names` in ALGORITHMS order, then the others as given."""
    names = list(names)
    return [a for a in ALGORITHMS if a in names] + [n for n in names if n not in LAWS]


def claimed_ordering() -> tuple[str, ...]:
    """The paper's claim, best first: each law fires fewer events and holds a lower error than the next."""
    return tuple(x.name for x in sorted((x for x in LAWS.values() if x.paper is not None),
                                        key=lambda x: x.paper.claimed_rank))


# -- parameter sections of mission and scenario files --------------------------------------------------------

def parameter_sections(cls: type) -> type:
    """Class decorator, applied under `@dataclass`: one field per law, named by its `section` and typed by its
    `params_type` (default: its defaults), after the class's own fields, so that the TOML loader
    (`etasmc_sitl.config.build`) reads `[proposed]`, `[alg37]`, `[alg27]` ... and refuses any other table;
    and the methods `params(algorithm)` and `with_params(algorithm, params)`."""
    annotations = cls.__dict__.get("__annotations__", {})
    added: dict[str, type] = {}
    for x in LAWS.values():
        if x.section in added and added[x.section] is x.params_type:
            continue                    # a variant of a law, sharing its table
        if x.section in annotations:
            raise ConfigError(f"{cls.__name__}: field {x.section!r} is also the parameter section of law {x.name!r}")
        annotations[x.section] = added[x.section] = x.params_type
        setattr(cls, x.section, dataclasses.field(default_factory=x.params_type))
    cls.__annotations__ = annotations
    cls.params = _params
    cls.with_params = _with_params
    return cls


def _params(self, algorithm: str):
    """The parameters of `algorithm` (its section of the file)."""
    return getattr(self, law(algorithm).section)


def _with_params(self, algorithm: str, params):
    """A copy with the parameters of `algorithm` replaced."""
    x = law(algorithm)
    return dataclasses.replace(self, **{x.section: x.check_params(params)})


