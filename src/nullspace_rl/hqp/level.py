"""One priority level of a hierarchical QP: rows ``A_ineq x <= b_ineq`` and ``A_eq x = b_eq``."""

from __future__ import annotations

import numpy as np

from .errors import HQPConfigError

_EMPTY_A = np.zeros((0, 0))
_EMPTY_A.flags.writeable = False
_EMPTY_B = np.zeros(0)
_EMPTY_B.flags.writeable = False
_NO_OVERFLOW = np.sqrt(np.finfo(np.float64).max)  # entries up to this over √n: n squares add up finite


def _as_rows(
    A, b, a_name: str, b_name: str, where: str, copy: bool = True, batched: bool = False, row_norms: bool = False
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Validate one (A, b) pair and return read-only float64 copies (or read-only views if
    ``copy`` is False and they already are float64 arrays).

    ``A`` must be 2-D real floating, ``b`` 1-D real floating with ``len(b) == A.shape[0]``,
    both finite (``batched``: one more leading axis on both, of equal length); with ``row_norms``
    also every row's squared norm ``‖A_i‖²`` (which the QP backends form when they scale a problem:
    an overflow there gave a solution marked solved that violates the rows). ``A = b = None``
    stands for zero rows (returned as ``None, None`` when ``batched``).
    """
    if A is None and b is None:
        return (None, None) if batched else (_EMPTY_A, _EMPTY_B)
    if A is None or b is None:
        given, missing = (a_name, b_name) if b is None else (b_name, a_name)
        raise HQPConfigError(f"{where}: {given} given without {missing}")
    A = _as_float_array(A, a_name, where, copy)
    b = _as_float_array(b, b_name, where, copy)
    extra = int(batched)
    if A.ndim != 2 + extra:
        raise HQPConfigError(f"{where}: {a_name} must be {2 + extra}-D, got shape {A.shape}")
    if b.ndim != 1 + extra:
        raise HQPConfigError(f"{where}: {b_name} must be {1 + extra}-D, got shape {b.shape}")
    if batched and b.shape[0] != A.shape[0]:
        raise HQPConfigError(f"{where}: {b_name} has {b.shape[0]} batch elements but {a_name} has {A.shape[0]}")
    if b.shape[extra] != A.shape[extra]:
        raise HQPConfigError(
            f"{where}: {b_name} has length {b.shape[extra]} but {a_name} has {A.shape[extra]} rows"
        )
    if not (np.isfinite(A).all() and np.isfinite(b).all()):
        bad = a_name if not np.isfinite(A).all() else b_name
        raise HQPConfigError(f"{where}: {bad} contains NaN or inf")
    if row_norms and A.size and np.abs(A).max() > _NO_OVERFLOW / np.sqrt(A.shape[-1]):  # else no ‖A_i‖² overflows
        with np.errstate(over="ignore"):
            squared_norms = np.einsum("...ij,...ij->...i", A, A)
        if not np.isfinite(squared_norms).all():
            raise HQPConfigError(f"{where}: the squared norm of an {a_name} row overflows float64 (entries up to "
                                 f"{np.abs(A).max():.3g}): scale the rows")
    A.flags.writeable = False
    b.flags.writeable = False
    return A, b


def _as_float_array(value, name: str, where: str, copy: bool = True) -> np.ndarray:
    """Copy ``value`` to float64 (a view when ``copy`` is False and it is float64 already),
    refusing integer, bool, complex and object dtypes."""
    try:
        arr = np.asarray(value)
    except ValueError as exc:  # e.g. rows of different lengths
        raise HQPConfigError(f"{where}: {name} is not an array of numbers ({exc})") from None
    if arr.dtype.kind != "f":
        raise HQPConfigError(f"{where}: {name} must have a real floating dtype, got {arr.dtype}")
    if not copy and arr.dtype == np.float64:
        return arr.view()  # its own flags: making it read-only leaves the caller's array alone
    return np.array(arr, dtype=np.float64, order="C", copy=True)


def _getstate(self) -> tuple[dict, tuple[str, ...]]:
    """For pickling and copying: the attributes, and the names of the read-only arrays among them."""
    state = {name: getattr(self, name) for name in self.__slots__}
    return state, tuple(name for name, value in state.items()
                        if isinstance(value, np.ndarray) and not value.flags.writeable)


def _setstate(self, state: tuple[dict, tuple[str, ...]]) -> None:
    """Set the attributes; the arrays that were read-only are made so again (numpy's copies are not)."""
    values, read_only = state
    for name, value in values.items():
        setattr(self, name, value)
    for name in read_only:
        values[name].flags.writeable = False


class Level:
    """Rows of one priority level: ``A_ineq x <= b_ineq`` and ``A_eq x = b_eq``.

    Either pair may be ``None`` (zero rows, stored as arrays of shape ``(0, 0)`` and
    ``(0,)``); a level with no rows at all is allowed and leaves the solution unchanged. Arrays are copied to read-only float64 and
    validated here, so a level that exists is well formed; only the number of
    columns is checked later, against ``n``, by :meth:`HierarchicalQP.solve`.

    ``copy=False`` keeps float64 arrays as read-only views instead of copies (the level then
    changes if the caller writes to the arrays it gave: it must not). ``validate=False`` also
    skips every check: for a caller that has already checked shapes, dtype (float64) and
    finiteness, and whose inequality rows cannot be too large to square (a robot's Jacobians),
    e.g. of a whole batch at once.

    A copy (``copy.copy``, ``copy.deepcopy``, pickling) keeps the arrays read-only.

    Raises:
        HQPConfigError: ``A`` without ``b`` (or the reverse), ``A`` not 2-D, ``b`` not
            1-D, ``len(b)`` different from the rows of ``A``, a non-floating or complex
            dtype, a NaN/inf entry, or a row whose squared norm overflows float64.
    """

    __slots__ = ("A_ineq", "b_ineq", "A_eq", "b_eq")

    A_ineq: np.ndarray
    b_ineq: np.ndarray
    A_eq: np.ndarray
    b_eq: np.ndarray

    def __init__(self, A_ineq=None, b_ineq=None, A_eq=None, b_eq=None, *, copy: bool = True, validate: bool = True):
        if validate:
            self.A_ineq, self.b_ineq = _as_rows(A_ineq, b_ineq, "A_ineq", "b_ineq", "Level", copy, row_norms=True)
            self.A_eq, self.b_eq = _as_rows(A_eq, b_eq, "A_eq", "b_eq", "Level", copy, row_norms=True)
            return
        self.A_ineq, self.b_ineq = (_EMPTY_A, _EMPTY_B) if A_ineq is None else (A_ineq, b_ineq)
        self.A_eq, self.b_eq = (_EMPTY_A, _EMPTY_B) if A_eq is None else (A_eq, b_eq)

    @property
    def m_ineq(self) -> int:
        """Number of inequality rows."""
        return self.b_ineq.shape[0]

    @property
    def m_eq(self) -> int:
        """Number of equality rows."""
        return self.b_eq.shape[0]

    @property
    def is_empty(self) -> bool:
        """True when the level has no rows."""
        return self.b_ineq.shape[0] == 0 and self.b_eq.shape[0] == 0

    def batch(self) -> LevelBatch:
        """This level as a :class:`LevelBatch` of one problem (views of its read-only arrays)."""
        return LevelBatch(
            *((None, None) if not self.m_ineq else (self.A_ineq[None], self.b_ineq[None])),
            *((None, None) if not self.m_eq else (self.A_eq[None], self.b_eq[None])),
            copy=False, validate=False,
        )

    def residual(self, x: np.ndarray) -> np.ndarray:
        """Slack of the rows at ``x``: ``[max(0, A_ineq x - b_ineq), A_eq x - b_eq]``."""
        w_ineq = np.maximum(self.A_ineq @ x - self.b_ineq, 0.0) if self.m_ineq else _EMPTY_B
        w_eq = self.A_eq @ x - self.b_eq if self.m_eq else _EMPTY_B
        return np.concatenate((w_ineq, w_eq))

    __getstate__ = _getstate
    __setstate__ = _setstate

    def __repr__(self) -> str:
        n = next((A.shape[1] for A in (self.A_ineq, self.A_eq) if A.shape[0]), None)
        return f"Level(m_ineq={self.m_ineq}, m_eq={self.m_eq}, n={n})"


class LevelBatch:
    """The rows of one priority level for ``B`` problems at once: ``A_ineq[i] x_i <= b_ineq[i]`` and
    ``A_eq[i] x_i = b_eq[i]`` for ``i < B``, every problem with the same numbers of rows.

    ``A_ineq`` is ``(B, m_ineq, n)`` and ``b_ineq`` ``(B, m_ineq)``, likewise the equality rows;
    either pair may be ``None`` (zero rows). Checked and copied as in :class:`Level` (``copy`` and
    ``validate`` as there), the batch axes of the given pairs must have one length.
    :meth:`Level.batch` makes a batch of one from a level without copying. A copy keeps the arrays
    read-only, as a :class:`Level`'s does.
    """

    __slots__ = ("A_ineq", "b_ineq", "A_eq", "b_eq", "batch_size", "m_ineq", "m_eq")

    def __init__(self, A_ineq=None, b_ineq=None, A_eq=None, b_eq=None, *, copy: bool = True, validate: bool = True):
        if validate:
            A_ineq, b_ineq = _as_rows(A_ineq, b_ineq, "A_ineq", "b_ineq", "LevelBatch", copy, batched=True,
                                      row_norms=True)
            A_eq, b_eq = _as_rows(A_eq, b_eq, "A_eq", "b_eq", "LevelBatch", copy, batched=True, row_norms=True)
            if A_ineq is not None and A_eq is not None and A_ineq.shape[0] != A_eq.shape[0]:
                raise HQPConfigError(f"LevelBatch: A_ineq has {A_ineq.shape[0]} batch elements but A_eq has "
                                     f"{A_eq.shape[0]}")
        self.A_ineq, self.b_ineq, self.A_eq, self.b_eq = A_ineq, b_ineq, A_eq, b_eq
        self.m_ineq = 0 if b_ineq is None else b_ineq.shape[1]
        self.m_eq = 0 if b_eq is None else b_eq.shape[1]
        given = b_ineq if b_ineq is not None else b_eq
        #: ``B``, or None for a level given no rows at all.
        self.batch_size: int | None = None if given is None else given.shape[0]

    @property
    def is_empty(self) -> bool:
        """True when the level has no rows."""
        return self.m_ineq == 0 and self.m_eq == 0

    def element(self, i: int) -> Level:
        """Problem ``i``'s rows as a :class:`Level` (read-only views, not checked again)."""
        return Level(
            *((None, None) if not self.m_ineq else (self.A_ineq[i], self.b_ineq[i])),
            *((None, None) if not self.m_eq else (self.A_eq[i], self.b_eq[i])),
            copy=False, validate=False,
        )

    __getstate__ = _getstate
    __setstate__ = _setstate

    def __repr__(self) -> str:
        A = self.A_ineq if self.m_ineq else self.A_eq
        n = None if A is None or not A.shape[1] else A.shape[2]
        return f"LevelBatch(batch_size={self.batch_size}, m_ineq={self.m_ineq}, m_eq={self.m_eq}, n={n})"
