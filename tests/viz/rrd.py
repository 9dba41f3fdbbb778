"""Read an .rrd back with Rerun's own reader (``rerun.chunk.RrdReader``) into plain Python."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Entity:
    static: dict = field(default_factory=dict)  # component -> value (one row each)
    rows: dict = field(default_factory=dict)  # step -> {component: value, "sim_time": timedelta}

    def series(self, component: str) -> list:
        """The component's values in step order (steps where it was logged)."""
        return [self.rows[s][component] for s in sorted(self.rows) if component in self.rows[s]]

    def steps(self, component: str) -> list[int]:
        return [s for s in sorted(self.rows) if component in self.rows[s]]


def read_rrd(path) -> dict[str, Entity]:
    """Every entity of the file's recording: its static components and its rows by ``step``."""
    from rerun.chunk import RrdReader

    entities: dict[str, Entity] = {}
    for chunk in RrdReader(path).stream():
        ent = entities.setdefault(chunk.entity_path, Entity())
        data = chunk.to_record_batch().to_pydict()
        comps = [k for k in data if k != "rerun.controls.RowId" and k not in ("log_time", "sim_time", "step")]
        for i in range(chunk.num_rows):
            if chunk.is_static:
                ent.static.update({k: data[k][i] for k in comps if data[k][i] is not None})
            else:
                row = ent.rows.setdefault(data["step"][i], {})
                row.update({k: data[k][i] for k in comps if data[k][i] is not None})
                row["sim_time"] = data["sim_time"][i]
    return entities
