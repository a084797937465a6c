"""The ECS core: entities, component stores, resources and change ticks.

Entities are plain integers. Components live in stores:

* a :class:`TableStore` keeps one row of a numpy structured array per entity, for small
  components (a camera's pose and lens, a light's direction);
* an :class:`ArrayStore` keeps, per entity, a bundle of numpy arrays that entity owns (a
  heightmap, a mesh, a shadow map).

Resources are singletons (framebuffer, depth buffer, input state, settings …) kept by name.

Change detection follows Bevy: the world has a tick counter that the schedule advances before
every system it runs; every store and resource remembers the tick of its last change; a system
asks :meth:`World.changed`, which compares that tick with the tick at which the *running*
system last ran. Nothing lives in module globals: tests build as many worlds as they like.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


class TableStore:
    """Rows of a structured numpy array, one per entity.

    Parameters
    ----------
    name : str
        Store name, used in error messages and change detection.
    dtype : numpy.dtype
        A structured dtype; its fields are the component's fields.
    capacity : int
        Initial number of rows; the table doubles when full.
    """

    def __init__(self, name: str, dtype: np.dtype, capacity: int = 4) -> None:
        self.name = name
        self.dtype = np.dtype(dtype)
        self.data = np.zeros(capacity, dtype=self.dtype)
        self.entities = np.full(capacity, -1, dtype=np.int32)
        self._row_of: dict[int, int] = {}
        self.changed_tick = 0

    def __len__(self) -> int:
        return len(self._row_of)

    def __contains__(self, entity: int) -> bool:
        return entity in self._row_of

    def row(self, entity: int) -> int:
        try:
            return self._row_of[entity]
        except KeyError:
            raise KeyError(f"entity {entity} has no {self.name!r} component") from None

    def _add(self, entity: int, values: dict[str, Any]) -> None:
        if entity in self._row_of:
            raise KeyError(f"entity {entity} already has a {self.name!r} component")
        n = len(self._row_of)
        if n == len(self.data):
            self.data = np.concatenate([self.data, np.zeros(n, dtype=self.dtype)])
            self.entities = np.concatenate([self.entities, np.full(n, -1, np.int32)])
        self._row_of[entity] = n
        self.entities[n] = entity
        self.data[n] = np.zeros((), dtype=self.dtype)
        for key, value in values.items():
            self._set(entity, key, value)

    def _remove(self, entity: int) -> None:
        row = self._row_of.pop(entity)
        last = len(self._row_of)
        if row != last:  # keep rows dense: move the last row into the hole
            moved = int(self.entities[last])
            self.data[row] = self.data[last]
            self.entities[row] = moved
            self._row_of[moved] = row
        self.entities[last] = -1

    def get(self, entity: int, field_name: str) -> Any:
        """A field of an entity's row (``"orbit.t0"`` reaches into a nested field); array
        fields are views, read only by convention: write through :meth:`World.set` so the
        change is recorded."""
        record = self.data[self.row(entity)]
        *path, last = field_name.split(".")
        for part in path:
            record = record[part]
        return record[last]

    def _set(self, entity: int, field_name: str, value: Any) -> None:
        record = self.data[self.row(entity)]
        *path, last = field_name.split(".")
        for part in path:
            record = record[part]
        record[last] = value

    def column(self, field_name: str) -> np.ndarray:
        """One field over all live rows (a view)."""
        return self.data[field_name][: len(self._row_of)]


class ArrayStore:
    """Per-entity bundles of arrays (an object with array attributes, or one array)."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.items: dict[int, Any] = {}
        self.changed_tick = 0

    def __contains__(self, entity: int) -> bool:
        return entity in self.items

    def __len__(self) -> int:
        return len(self.items)


@dataclass
class _Resource:
    value: Any
    changed_tick: int = 0


@dataclass
class World:
    """Entities, their components and the singletons the systems share.

    ``tick`` is advanced by the schedule before each system runs; ``last_run`` is the tick at
    which the system now running last ran (0 before its first run), so ``changed(name)``
    answers "changed since this system last looked?".
    """

    tick: int = 1
    last_run: int = 0
    _next_entity: int = 0
    _tables: dict[str, TableStore] = field(default_factory=dict)
    _arrays: dict[str, ArrayStore] = field(default_factory=dict)
    _resources: dict[str, _Resource] = field(default_factory=dict)
    _entities: set[int] = field(default_factory=set)

    # -- entities -----------------------------------------------------------------------------
    def spawn(self) -> int:
        entity = self._next_entity
        self._next_entity += 1
        self._entities.add(entity)
        return entity

    def despawn(self, entity: int) -> None:
        self._entities.remove(entity)
        for store in self._tables.values():
            if entity in store:
                store._remove(entity)
                store.changed_tick = self.tick
        for store in self._arrays.values():
            if entity in store:
                del store.items[entity]
                store.changed_tick = self.tick

    @property
    def entities(self) -> frozenset[int]:
        return frozenset(self._entities)

    # -- component stores ---------------------------------------------------------------------
    def register_table(self, name: str, dtype: np.dtype) -> TableStore:
        if name in self._tables or name in self._arrays:
            raise KeyError(f"component {name!r} is already registered")
        store = self._tables[name] = TableStore(name, dtype)
        return store

    def register_array(self, name: str) -> ArrayStore:
        if name in self._tables or name in self._arrays:
            raise KeyError(f"component {name!r} is already registered")
        store = self._arrays[name] = ArrayStore(name)
        return store

    def table(self, name: str) -> TableStore:
        return self._tables[name]

    def insert(self, entity: int, name: str, value: Any = None, **fields: Any) -> None:
        """Attach a component: ``fields`` for a table store, ``value`` for an array store."""
        if entity not in self._entities:
            raise KeyError(f"entity {entity} does not exist")
        if name in self._tables:
            self._tables[name]._add(entity, fields)
            self._tables[name].changed_tick = self.tick
        else:
            self._arrays[name].items[entity] = value
            self._arrays[name].changed_tick = self.tick

    def get(self, entity: int, name: str, field_name: str | None = None) -> Any:
        """A table field (``field_name`` given) or an array component (``field_name`` None)."""
        if field_name is not None:
            return self._tables[name].get(entity, field_name)
        return self._arrays[name].items[entity]

    def set(self, entity: int, name: str, field_name: str, value: Any) -> None:
        """Write one field (dotted for nested fields) of an entity's table row and record
        the change."""
        store = self._tables[name]
        store._set(entity, field_name, value)
        store.changed_tick = self.tick

    def put(self, entity: int, name: str, value: Any) -> None:
        """Attach or replace an entity's array component and record the change."""
        if entity not in self._entities:
            raise KeyError(f"entity {entity} does not exist")
        store = self._arrays[name]
        store.items[entity] = value
        store.changed_tick = self.tick

    def has(self, entity: int, name: str) -> bool:
        store = self._tables.get(name) or self._arrays.get(name)
        return store is not None and entity in store

    def query(self, name: str) -> list[int]:
        """Entities that have component ``name``, in insertion order for tables."""
        if name in self._tables:
            store = self._tables[name]
            return [int(e) for e in store.entities[: len(store)]]
        return list(self._arrays[name].items)

    def single(self, name: str) -> int:
        """The one entity that has component ``name`` (the scene's camera, light, terrain);
        a KeyError unless there is exactly one."""
        store = self._tables[name] if name in self._tables else self._arrays.get(name)
        if store is None:
            raise KeyError(f"no component {name!r}")
        if len(store) != 1:
            raise KeyError(f"{len(store)} entities have a {name!r} component, expected exactly one")
        if isinstance(store, TableStore):
            return int(store.entities[0])
        return next(iter(store.items))

    def row(self, name: str, entity: int | None = None) -> np.void:
        """An entity's row of table ``name`` (the single entity's when ``entity`` is None), as a
        view: ``row["position"]``, ``row["orbit"]["t0"]`` read the live values. A system reads
        through it and writes through :meth:`set`, which records the change. Valid until the
        next entity gets a ``name`` component (the table may then grow)."""
        store = self._tables[name]
        return store.data[store.row(self.single(name) if entity is None else entity)]

    # -- resources ----------------------------------------------------------------------------
    def insert_resource(self, name: str, value: Any) -> None:
        self._resources[name] = _Resource(value, self.tick)

    def resource(self, name: str) -> Any:
        try:
            return self._resources[name].value
        except KeyError:
            raise KeyError(f"no resource {name!r}") from None

    def has_resource(self, name: str) -> bool:
        return name in self._resources

    def mark_changed(self, name: str) -> None:
        """Record that a store or resource changed in place (after writing into its arrays)."""
        if name in self._resources:
            self._resources[name].changed_tick = self.tick
        elif name in self._tables:
            self._tables[name].changed_tick = self.tick
        elif name in self._arrays:
            self._arrays[name].changed_tick = self.tick
        else:
            raise KeyError(f"no store or resource {name!r}")

    # -- change detection ---------------------------------------------------------------------
    def changed_tick(self, name: str) -> int:
        if name in self._resources:
            return self._resources[name].changed_tick
        if name in self._tables:
            return self._tables[name].changed_tick
        if name in self._arrays:
            return self._arrays[name].changed_tick
        raise KeyError(f"no store or resource {name!r}")

    def changed(self, *names: str) -> bool:
        """True if any named store or resource changed since the running system last ran."""
        return any(self.changed_tick(n) > self.last_run for n in names)
