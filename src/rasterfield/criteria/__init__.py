"""The paper's criteria, one module each, and the registry that maps their names to them.

A criterion declares everything about itself in one place (as gmsh keeps each field's options
beside its evaluation): its config keys with their checks, its raster computation, its exact
counterpart, whether it is a width (f = w / n, with the cut-off of Sec. 3.5 and an
"elements across" report) and the coastline sets it reads. Nothing outside a criterion's module
and this registry spells the criterion's name.

>>> from rasterfield import criteria
>>> sorted(criteria.names())
['group', 'hessian', 'proximity', 'strait', 'wavelength']

Adding one: subclass :class:`Criterion`, then ``criteria.register(MyCriterion())``
(see the README, "Adding a criterion").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from typing import TYPE_CHECKING

from rasterfield._validate import ConfigError, check_number, check_string

if TYPE_CHECKING:
    from rasterfield.config import FieldConfig


@dataclass(frozen=True)
class Key:
    """One config key of a criterion beyond ``name``, ``criterion`` and the ramp.

    ``kind``: ``"number"``, ``"string"`` (then ``choices`` may restrict it) or ``"set"`` (the name
    of a ``[sets.X]`` table). ``default`` applies when the key is absent and not ``required``.
    """

    kind: str
    required: bool = False
    default: Any = None
    choices: tuple = ()
    positive: bool = False
    minimum: float | None = None
    doc: str = ""

    def parse(self, table: dict, key: str, where: str, sets) -> Any:
        if key not in table:
            if self.required:
                raise ConfigError(f"{where}: missing key {key!r}")
            return self.default
        if self.kind == "number":
            return check_number(table[key], key, where, positive=self.positive,
                                minimum=self.minimum)
        value = check_string(table[key], key, where)
        if self.kind == "set" and value not in sets:
            raise ConfigError(f"{where}: {key} = {value!r} is not a set; sets: {sorted(sets)}")
        if self.choices and value not in self.choices:
            raise ConfigError(f"{where}: {key} must be one of {list(self.choices)}, "
                              f"got {value!r}")
        return value


class Criterion:
    """Base class of a criterion: override what differs.

    Attributes
    ----------
    name : str
        What ``criterion =`` says in the config.
    keys : dict of str -> Key
        The config keys of the criterion.
    needs : {"coastlines", "bathymetry"}
        The input the criterion reads.
    is_width : bool
        f = w / n with the cut-off of Sec. 3.5 (Eq. 19: w_max = n f_max); the mesh report counts
        elements across its narrowest sections.
    whole_coastlines : bool
        Its sets must hold whole coastlines: a clipped set (``[sets.X] clip``) is refused.
    """

    name: ClassVar[str] = ""
    keys: ClassVar[dict[str, Key]] = {}
    needs: ClassVar[str] = "coastlines"
    is_width: ClassVar[bool] = False
    whole_coastlines: ClassVar[bool] = False

    def parse(self, table: dict, where: str, sets) -> dict:
        """The criterion's parameters from its ``[[fields]]`` table (keys already known-checked)."""
        params = {key: spec.parse(table, key, where, sets) for key, spec in self.keys.items()}
        self.check(params, where)
        return params

    def check(self, params: dict, where: str) -> None:
        """Checks between keys; raise ConfigError naming ``where``."""

    def sets(self, fc: FieldConfig) -> dict[str, str]:
        """The coastline sets the field reads, as role -> set name (``set=None`` is all)."""
        return {key: fc.params[key] for key, spec in self.keys.items()
                if spec.kind == "set" and fc.params.get(key) is not None}

    def reach(self, fc: FieldConfig) -> float:
        """How far (true length) a coastline can change the field: beyond it f = f_max."""
        return 0.0

    def box(self, fc: FieldConfig, near: list):
        """The cells where the field can differ from f_max (a :class:`rasterfield.grid.Box`),
        from ``near``: for each set of :meth:`sets` (or all coastlines when it names none), the
        box of the cells within :meth:`reach` of its coastlines. By default within reach of
        every set: override for a criterion that can act near any one of them."""
        box = near[0]
        for b in near[1:]:
            box = box & b
        return box

    def reads_all(self, fc: FieldConfig) -> bool:
        """Whether the raster computation reads the distance to all coastlines (the cut-off of
        a width, or a proximity to no set in particular)."""
        return self.is_width or not self.sets(fc)

    def validate(self, fc: FieldConfig, sets: dict, ids) -> None:
        """Checks on the coastlines the sets resolved to (positions into ``ids``), once for the
        raster and the exact side."""

    def raster(self, fc: FieldConfig, work) -> tuple[Any, dict]:
        """The criterion f on the output grid (float32, true lengths) and a report dict;
        ``work`` is the pipeline's :class:`rasterfield.pipeline.FieldWork`, the field's window.
        A coastline criterion saturates at f_max (the ramp does beyond it), so that only the
        sources within its reach can change it."""
        raise NotImplementedError

    def exact_plan(self, fc: FieldConfig, ev):
        """What the exact evaluation of the field needs, built once (trees of coastline
        segments from ``ev``, the :class:`rasterfield.exact.ExactField`); None: the criterion
        has no exact counterpart (the raster is its reference)."""
        return None

    def exact(self, fc: FieldConfig, ev, plan, points) -> dict:
        """The exact criterion at points (n, 2) inside the grid: ``{"criterion": f (true
        length, float64) clipped at f_max, ...}`` (width criteria add their pieces: ``width``,
        ``d_near``, ``d_other``, ``d_all`` in grid CRS units)."""
        raise NotImplementedError

    def lipschitz(self, fc: FieldConfig) -> float | None:
        """Slope of f in the raster's distances (a distance is within half a cell diagonal of
        the exact one, so f is within this times that), or None where no such bound holds."""
        return None

    def width(self, fc: FieldConfig, f):
        """For a width: w from the criterion, w = f n (Eq. 13)."""
        return f * fc.params["n"]

    def shores(self, fc: FieldConfig, sets) -> list[tuple]:
        """For a width: the pairs of coastline sets (positions) whose water the field measures;
        the mesh geometry keeps that water open however thin it is."""
        raise NotImplementedError

    def sides(self, fc: FieldConfig, coastlines, sets, point):
        """For a width: the two shores of the cross-section through ``point`` (a shapely Point)
        as ``([geometry_a, geometry_b], [positions_a, positions_b])``."""
        raise NotImplementedError


_REGISTRY: dict[str, Criterion] = {}


def register(criterion: Criterion, replace: bool = False) -> Criterion:
    """Make ``criterion`` known by its ``name``; a name taken already is an error unless
    ``replace``. Returns the criterion (usable as a decorator on an instance)."""
    if not isinstance(criterion, Criterion) or not criterion.name:
        raise TypeError("register() takes a Criterion instance with a name")
    if criterion.name in _REGISTRY and not replace:
        raise ValueError(f"criterion {criterion.name!r} is registered already")
    _REGISTRY[criterion.name] = criterion
    return criterion


def unregister(name: str) -> None:
    """Forget criterion ``name`` (for tests that register their own)."""
    _REGISTRY.pop(name, None)


def get(name: str) -> Criterion:
    """The criterion called ``name``; KeyError listing the known ones otherwise."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown criterion {name!r}; known: {sorted(_REGISTRY)}") from None


def of(fc: FieldConfig) -> Criterion:
    """The criterion of a field."""
    return get(fc.criterion)


def names() -> list[str]:
    return list(_REGISTRY)


def _builtins():
    from rasterfield.criteria.group import Group
    from rasterfield.criteria.hessian import Hessian
    from rasterfield.criteria.proximity import Proximity
    from rasterfield.criteria.strait import Strait
    from rasterfield.criteria.wavelength import Wavelength

    for c in (Proximity(), Strait(), Group(), Hessian(), Wavelength()):
        register(c)


_builtins()
