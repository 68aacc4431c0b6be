"""One small registry type for every swappable part: encoders, rules, poolings, bodies.

A :class:`Registry` maps a name to an :class:`Entry`. An entry's target is
either the object itself or a lazy ``"module:attr"`` string that is imported
only when the entry is first used, so an optional extra (say, MuJoCo) costs
nothing until somebody asks for it. Each entry declares what it accepts in
an :class:`Accepts` (whether it takes ``:arg``, an encoder its poolings, the
optional extra it needs), so configs ask the registry instead of
hard-coding plugin knowledge.

Third-party packages add entries without editing this package through
package entry points: a distribution that declares, in its
``pyproject.toml``::

    [project.entry-points."mirror_imitation.rules"]
    softdot = "my_package.rules:SOFTDOT"

makes ``softdot`` known to :data:`mirror_imitation.core.rules.RULES` (the
group is the registry's ``group``). Entry points are read on the first
lookup that the built-in entries cannot answer.
"""

from __future__ import annotations

import importlib
import importlib.metadata
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any, Generic, Literal, TypeVar

T = TypeVar("T")


def load_target(target: str) -> Any:
    """Import ``"package.module:attr"`` (``attr`` may be dotted) and return the attribute."""
    module_name, sep, attr = target.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"a lazy registry target is 'module:attr', got {target!r}")
    obj: Any = importlib.import_module(module_name)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


@dataclass(frozen=True)
class Accepts:
    """What a registered part accepts, declared when it is registered.

    Attributes:
        arg: what the ``:arg`` of a spec ``name:arg`` means (e.g. ``"S"``, ``"PATH"``,
            ``"G: the grid side"``); ``None`` if the part takes no ``:arg``.
        needs_arg: the part must be given its ``:arg``.
        check_arg: called with the ``:arg`` (``None`` if absent) when a spec is checked;
            raises ``ValueError`` saying what to give.
        poolings: an encoder's token poolings: ``"tokens"`` (any registered pooling
            can pool its tokens) or the pooling names it takes.
        extra: the optional extra the part needs (``pip install -e '.[extra]'``).
    """

    arg: str | None = None
    needs_arg: bool = False
    check_arg: Callable[[str | None], object] | None = None
    poolings: Literal["tokens"] | tuple[str, ...] = ("cls",)
    extra: str | None = None

    def __post_init__(self) -> None:
        if self.needs_arg and self.arg is None:
            raise ValueError("Accepts(needs_arg=True) needs arg, the description of the ':arg' it needs")
        if isinstance(self.poolings, str) and self.poolings != "tokens":
            raise ValueError(f"Accepts.poolings is 'tokens' or a tuple of pooling names, got {self.poolings!r}")
        if isinstance(self.poolings, list):
            object.__setattr__(self, "poolings", tuple(self.poolings))
        if self.check_arg is not None and not callable(self.check_arg):
            raise ValueError(f"Accepts.check_arg must be a function of the ':arg', got {self.check_arg!r}")

    @classmethod
    def of(cls, value: Accepts | Mapping[str, Any] | None) -> Accepts:
        """``value`` as an :class:`Accepts` (a mapping of its field names, as older plugins give, is converted)."""
        if value is None:
            return cls()
        if isinstance(value, Accepts):
            return value
        if not isinstance(value, Mapping):
            raise ValueError(f"accepts must be an Accepts (mirror_imitation.registry), got {value!r}")
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(value) - names)
        if unknown:
            raise ValueError(f"unknown accepts field(s) {unknown}; fields: {', '.join(sorted(names))}")
        return cls(**dict(value))

    def over(self, base: Accepts) -> Accepts:
        """``base`` with the fields this one sets (those that differ from the defaults) put over it."""
        default = Accepts()
        changed = {
            f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) != getattr(default, f.name)
        }
        return replace(base, **changed)


@dataclass
class Entry(Generic[T]):
    """A registered part: its name, its (possibly lazy) target, what it accepts, a one-line doc.

    A target object that carries its own ``accepts`` (an :class:`Accepts`) provides the
    fields the registration leaves at their defaults.
    """

    name: str
    target: Any
    accepts: Accepts = field(default_factory=Accepts)
    doc: str = ""
    source: str = "builtin"
    _loaded: Any = field(default=None, repr=False, compare=False)

    def load(self) -> T:
        """The target object (imported on first use when the target is a ``"module:attr"`` string)."""
        if self._loaded is None:
            self._loaded = load_target(self.target) if isinstance(self.target, str) else self.target
            own = getattr(self._loaded, "accepts", None)
            if isinstance(own, (Accepts, Mapping)):
                self.accepts = self.accepts.over(Accepts.of(own))
        return self._loaded  # type: ignore[no-any-return]


class Registry(Generic[T]):
    """Named entries of one kind (``kind`` is used in messages, ``group`` names the entry-point group).

    Example::

        RULES = Registry("association rule", "mirror_imitation.rules")
        RULES.register("dot", DOT, doc="the paper's q K^T / d")
        RULES.load("dot")                 # the Rule object
        RULES.register("mine", "my_pkg.rules:MINE")   # imported on first use
    """

    def __init__(self, kind: str, group: str) -> None:
        self.kind = kind
        self.group = group
        self._entries: dict[str, Entry[T]] = {}
        self._entry_points_read = False

    def register(
        self,
        name: str,
        target: Any,
        *,
        accepts: Accepts | Mapping[str, Any] | None = None,
        doc: str = "",
        replace: bool = False,
    ) -> Entry[T]:
        """Add ``target`` (an object or ``"module:attr"``) under ``name``.

        ``accepts`` declares what the part accepts (an :class:`Accepts`; a mapping of its
        field names is converted).

        Raises:
            ValueError: ``name`` is empty, holds ``:`` or whitespace, or is taken (unless ``replace``);
                ``accepts`` names an unknown field.
        """
        if not isinstance(name, str) or not name or ":" in name or any(c.isspace() for c in name):
            raise ValueError(f"a {self.kind} name is a non-empty string without ':' or spaces, got {name!r}")
        if name in self._entries and not replace:
            raise ValueError(f"{self.kind} {name!r} is already registered; pass replace=True to override it")
        entry: Entry[T] = Entry(name, target, Accepts.of(accepts), doc)
        self._entries[name] = entry
        return entry

    def unregister(self, name: str) -> None:
        """Remove ``name`` (used by tests and by plugins that replace a part)."""
        self._entries.pop(name, None)

    def _read_entry_points(self) -> None:
        if self._entry_points_read:
            return
        self._entry_points_read = True
        for ep in importlib.metadata.entry_points(group=self.group):
            if ep.name not in self._entries:
                entry = self.register(ep.name, ep.value, doc=f"from {ep.value}")
                entry.source = f"entry point {self.group}"

    def get(self, name: str) -> Entry[T]:
        """The entry called ``name``; the error lists every known name."""
        if name not in self._entries:
            self._read_entry_points()
        if name not in self._entries:
            raise ValueError(f"unknown {self.kind} {name!r}; known: {', '.join(self.names())}")
        return self._entries[name]

    def resolve(self, spec: object, *, example: str) -> tuple[Entry[T], str | None]:
        """Parse a spec ``name[:arg]`` against the registry: the entry and the arg (``None`` if absent).

        An entry takes ``:arg`` only if its :attr:`Accepts.arg` is set; with
        :attr:`Accepts.needs_arg` it must have one; :attr:`Accepts.check_arg` checks it.

        Raises:
            ValueError: not a non-empty string, an unknown name (the message lists
                the known ones), an arg the entry does not take, a missing one, or one
                its ``check_arg`` refuses.
        """
        if not isinstance(spec, str) or not spec:
            raise ValueError(f"{self.kind} must be a name such as {example!r}, got {spec!r}")
        name, sep, arg = spec.partition(":")
        if name not in self:
            raise ValueError(
                f"unknown {self.kind} {name!r} (spec {spec!r}); known: {', '.join(self.names())}; e.g. {example!r}"
            )
        entry = self.get(name)
        accepts = entry.accepts
        if sep and accepts.arg is None:
            raise ValueError(f"{self.kind} {name!r} takes no ':arg' (got {spec}); use plain {name!r}")
        if accepts.needs_arg and not arg:
            raise ValueError(f"{self.kind} {name!r} needs {name}:{accepts.arg}")
        if accepts.check_arg is not None:
            accepts.check_arg(arg if sep else None)
        return entry, (arg if sep else None)

    def load(self, name: str) -> T:
        """The object registered under ``name`` (imported now if it was lazy)."""
        return self.get(name).load()

    def names(self) -> list[str]:
        """Every registered name (built-in and from entry points), sorted."""
        self._read_entry_points()
        return sorted(self._entries)

    def __getitem__(self, name: str) -> T:
        """``registry[name]``: the same as :meth:`load`."""
        return self.load(name)

    def __contains__(self, name: object) -> bool:
        if not isinstance(name, str):
            return False
        if name not in self._entries:
            self._read_entry_points()
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self.names())

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}, {self.names()})"
