"""The learning-law protocol and the registry the configuration finds laws in.

A law is one class: ``update(record)`` returns the next trial's
feedforward, ``lifted_parts()`` says what the convergence analysis needs of
it, ``options`` lists its configuration keys (``[law]`` keys beside the
feedback and the Q-filter) with their defaults, ``validate_options`` checks
them and ``from_problem`` builds the law for a resolved problem.  Registered
with :func:`register_law`, it is usable from TOML, ``ilc run --law`` and
``ilc analyze`` without touching another file.

A law may carry a current-cycle operator (``law.feedback``) that the trial
runner applies *during* the trial, continuously inside the ClosedLoop FMU or
sampled in the master; ``record.u_fb`` is what it applied.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

import numpy as np

from ..errors import ConfigurationError
from ..plant.vocabulary import Actuation
from .operators import Gain, QFilter
from .record import TrialRecord

if TYPE_CHECKING:   # the lifted models import scipy: not at run time of a law's module
    from ..analysis.lifted import TrialModel

__all__ = ["ProblemView", "LiftedParts", "LearningLaw", "LAWS", "register_law", "law_class",
           "law_types"]


class ProblemView(Protocol):
    """What a law reads of a resolved problem (:class:`ilc.experiment.Problem` is one).

    The problem is built above this layer; laws only see this much of it.
    """

    @property
    def law(self) -> Any:
        """The law configuration: ``.options`` (dict) and ``.q_filter()``."""

    @property
    def feedback(self) -> Gain | None:
        """The designed current-cycle feedback."""

    def trial_model(self) -> TrialModel:
        """The linear trial model of the problem."""


@dataclass(frozen=True)
class LiftedParts:
    """What the lifted analysis needs of a law (its update from trial k's error).

    Attributes
    ----------
    stored_feedback : Gain or None
        The part of the current-cycle torque stored into the next feedforward,
        ``u_{k+1} = u_k + L e_k(t)`` (the law's whole ``feedback`` for
        current-cycle ILC).
    learning : Gain or None
        Previous-cycle operator ``L`` of ``u_{k+1} = u_k + L e_k(t + s h)``.
    shift : int
        ``s`` of ``learning``.
    operator : LinearOperator or None
        Any other learning operator ``e(t_1..t_N) -> du(t_0..t_N)`` (norm-optimal).
    """

    stored_feedback: Gain | None = None
    learning: Gain | None = None
    shift: int = 0
    operator: Any = None

    @property
    def kind(self) -> str | None:
        """``"current"``, ``"previous"`` or None: which Arimoto condition applies."""
        if self.stored_feedback is not None:
            return "current"
        return "previous" if self.learning is not None else None

    @property
    def condition_gain(self) -> Gain | None:
        """The gain the continuous and lifted conditions are evaluated for."""
        return self.stored_feedback if self.stored_feedback is not None else self.learning


class LearningLaw:
    """Base class of the learning laws (see the module docstring for the protocol).

    Attributes
    ----------
    type : str
        Registry key (``law.type`` of an experiment).
    options : dict
        Configuration keys of the law and their defaults.
    needs_feedback : bool
        Whether the law stores a current-cycle feedback (it then needs one).
    feedback : Gain or None
        Current-cycle operator the runner applies during each trial.
    q_filter : QFilter or None
        Robustness filter applied to the updated feedforward.
    """

    type: ClassVar[str] = ""
    options: ClassVar[dict[str, Any]] = {}
    needs_feedback: ClassVar[bool] = False
    feedback: Gain | None = None
    q_filter: QFilter | None = None
    name = "law"

    @classmethod
    def validate_options(cls, options: dict[str, Any], actuation: Actuation) -> None:
        """Check the law's options for a reading; raise naming the key.

        Parameters
        ----------
        options : dict
            The law's options, completed with the defaults of :attr:`options`.
        actuation : Actuation
            Which torques are actuated (a gain on another torque is an error:
            :meth:`Actuation.check_gain`).

        Raises
        ------
        ConfigurationError
            Naming the bad ``law.KEY``.
        """

    @classmethod
    def from_problem(cls, problem: ProblemView) -> LearningLaw:
        """The law of a resolved problem (its options, feedback and Q-filter)."""
        raise NotImplementedError

    def reset(self) -> None:
        """Forget any memory kept between trials (before a new run)."""

    def update(self, record: TrialRecord) -> np.ndarray:
        """Next trial's feedforward from the record of the trial just run.

        Parameters
        ----------
        record : TrialRecord
            Traces of trial k (its feedforward ``u_ff``, errors, applied torques).

        Returns
        -------
        ndarray, shape (N+1, 2)
            The feedforward ``u_{k+1}`` on the node grid.
        """
        raise NotImplementedError

    def lifted_parts(self) -> LiftedParts:
        """What the lifted analysis needs of this law."""
        raise ConfigurationError(f"no lifted model for the law {self.type or self.name!r}")

    def error_weights(self) -> np.ndarray:
        """Per-channel weights of the error norm the law's guarantee is stated in."""
        return np.ones(4)

    def model_guarantee(self, steps: int = 60) -> dict | None:
        """What the law promises on its own linear model.

        Parameters
        ----------
        steps : int, optional
            Iterations of any iterative estimate behind the promise (e.g.
            Lanczos steps); laws without one ignore it.

        Returns
        -------
        dict or None
            The promised numbers, or None: nothing beyond the convergence conditions.
        """
        return None

    def _finish(self, record: TrialRecord, u: np.ndarray) -> np.ndarray:
        if self.q_filter is not None:
            u = self.q_filter(record.t, u)
        return u

    def describe(self) -> str:
        """Short human-readable description."""
        return self.name


class LawRegistry(Mapping):
    """The registered laws, ``{type: class}`` in registration order.

    A law whose module is slow to import (the norm-optimal laws need scipy)
    can be registered by name first (:meth:`defer`): its module is imported
    when the law is first looked up, so listing the types or running
    another law does not import it.
    """

    def __init__(self):
        self._laws: dict[str, type[LearningLaw] | None] = {}
        self._modules: dict[str, str] = {}

    def defer(self, name: str, module: str) -> None:
        """Register ``name`` as defined (with :func:`register_law`) in ``module``.

        Parameters
        ----------
        name : str
            The law's ``type``.
        module : str
            The module to import when the law is first looked up.
        """
        self._laws.setdefault(name, None)
        self._modules[name] = module

    def add(self, cls: type[LearningLaw]) -> None:
        """Register ``cls`` under ``cls.type`` (in a deferred name's place).

        Parameters
        ----------
        cls : type
            A :class:`LearningLaw` subclass.
        """
        if not cls.type or self._laws.get(cls.type) is not None:
            raise ValueError(f"law type {cls.type!r} is empty or registered twice")
        self._laws[cls.type] = cls

    def __getitem__(self, name: str) -> type[LearningLaw]:
        cls = self._laws[name]
        if cls is None:
            importlib.import_module(self._modules[name])
            cls = self._laws[name]
            if cls is None:
                raise KeyError(f"{self._modules[name]} does not register the law {name!r}")
        return cls

    def __contains__(self, name) -> bool:
        return name in self._laws

    def __iter__(self) -> Iterator[str]:
        return iter(list(self._laws))

    def __len__(self) -> int:
        return len(self._laws)


#: the registered laws: ``{type: class}``
LAWS = LawRegistry()


def register_law(cls: type[LearningLaw]) -> type[LearningLaw]:
    """Class decorator: make a law available under ``cls.type``."""
    LAWS.add(cls)
    return cls


def law_class(name: str) -> type[LearningLaw]:
    """The law registered as ``name`` (a :class:`ConfigurationError` naming the known ones)."""
    try:
        return LAWS[name]
    except (KeyError, TypeError):
        raise ConfigurationError(f"law.type must be one of {', '.join(LAWS)}; "
                                 f"got {name!r}") from None


def law_types() -> tuple[str, ...]:
    """The registered law types, in registration order."""
    return tuple(LAWS)
