"""Two machines on two designs of one site, through the real rosbridge_server (ROS 1).

Each machine has its namespace (``/heap1/design/...``); rospy nodes on each namespace must
receive every revision of that machine's design, in order, and nothing of the other; a map
a machine publishes is stored as a survey that names the machine.
"""

from __future__ import annotations

import io
import json
import time

import numpy as np

from .conftest import FRAME, Service, ground_npy, make_site, small_spec, wait_until
from .test_real_rosbridge import _end, _receiver, _records

SITE = "two-machines"


def _post_ground(c, z: np.ndarray) -> None:
    buf = io.BytesIO()
    np.save(buf, z.astype(np.float32))
    r = c.post(
        f"/v1/sites/{SITE}/surveys",
        params={"source": "manual", "format": "npy"},
        content=buf.getvalue(),
        headers={"Content-Type": "application/x-npy"},
    )
    assert r.status_code == 201, r.text


def _desired(c, design_id: int, number: int) -> np.ndarray:
    r = c.get(f"/v1/sites/{SITE}/designs/{design_id}/revisions/{number}/desired?format=npy")
    assert r.status_code == 200, r.text
    return np.load(io.BytesIO(r.content))


def _collapsed(maps: list[np.ndarray]) -> list[np.ndarray]:
    out: list[np.ndarray] = []
    for z in maps:
        if not out or not np.array_equal(out[-1], z, equal_nan=True):
            out.append(z)
    return out


def _maps_in_order(records: list[dict]) -> list[np.ndarray]:
    """The desired layer of each map in stamp order, a repeat of the previous one dropped.

    rospy may hand a latched message twice, and the link re-sends the newest revision after
    a reconnect; neither is a new revision.
    """
    maps = []
    for r in sorted(records, key=lambda r: r["stamp_ns"]):
        (_, size_y, _), (_, size_x, _) = r["layout"][0]
        data = np.array([np.nan if v is None else v for v in r["data"][0]], dtype=np.float32)
        maps.append(data.reshape(size_y, size_x)[::-1, ::-1])  # back to z[row, col]
    return _collapsed(maps)


def test_two_machines_on_two_designs_each_get_only_their_own_revisions_in_order(
    real_ros1, db_url, tmp_path
):
    nodes = {
        name: _receiver(
            real_ros1,
            tmp_path / f"{name}.jsonl",
            map_topic=f"/{name}/design/desired_elevation_map",
            path_topic=f"/{name}/design/path",
        )
        for name in ("heap1", "heap2")
    }
    service = Service(db_url, rosbridge_url=real_ros1.url)
    publisher = None
    try:
        c = service.client()
        design_a = make_site(c, SITE)
        spec_b = small_spec()
        spec_b["name"] = "b"
        spec_b["design_line"]["points"] = [[x, 6.0] for x, _ in spec_b["design_line"]["points"]]
        r = c.post(f"/v1/sites/{SITE}/designs", json={"name": "b", "spec": spec_b})
        assert r.status_code == 201, r.text
        design_b = r.json()["id"]
        for name, design in (("heap1", design_a), ("heap2", design_b)):
            body = {
                "name": name,
                "ros_namespace": f"/{name}",
                "ros_version": 1,
                "design_id": design,
            }
            r = c.post(f"/v1/sites/{SITE}/machines", json=body)
            assert r.status_code == 201, r.text
            assert r.json()["topics"]["desired"] == f"/{name}/design/desired_elevation_map"
        assert c.post(f"/v1/sites/{SITE}/machines", json=body).status_code == 409
        ground, _ = ground_npy()
        for k in range(3):  # three surveys: revisions 2, 3, 4 of both designs
            z = ground.copy()
            z[20 + 10 * k : 30 + 10 * k, 30:110] -= 0.1 * (k + 1)
            _post_ground(c, z)
        latest = f"/v1/sites/{SITE}/designs/{{}}/revisions/latest"
        assert wait_until(
            lambda: all(
                c.get(latest.format(d)).json()["number"] == 4 for d in (design_a, design_b)
            ),
            deadline_s=60,
        )
        machines = (("heap1", design_a, design_b), ("heap2", design_b, design_a))
        expected = {
            name: _collapsed([_desired(c, design, n) for n in (1, 2, 3, 4)])
            for name, design, _ in machines
        }
        for name, _, _ in machines:
            topic = f"/{name}/design/desired_elevation_map"
            assert wait_until(
                lambda out=tmp_path / f"{name}.jsonl", topic=topic, n=len(expected[name]): (
                    len(_maps_in_order(_records(out, topic))) >= n
                ),
                deadline_s=30,
            )
        time.sleep(1.0)  # nothing more may come, to either machine
        for name, _, other in machines:
            topic = f"/{name}/design/desired_elevation_map"
            out = tmp_path / f"{name}.jsonl"
            got = _maps_in_order(_records(out, topic))
            others = [_desired(c, other, n) for n in (1, 2, 3, 4)]
            assert len(got) == len(expected[name])
            for k, (z, want) in enumerate(zip(got, expected[name], strict=True)):
                assert np.array_equal(z, want, equal_nan=True), (name, k)
                assert not any(np.array_equal(z, o, equal_nan=True) for o in others), (name, k)
            paths = _records(out, f"/{name}/design/path")
            assert {p["stamp_ns"] for p in paths} >= {r["stamp_ns"] for r in _records(out, topic)}
        # heap1's own map comes back as a survey naming heap1
        spec = {
            "resolution": FRAME["resolution_m"],
            "origin_x": FRAME["origin_x_m"],
            "origin_y": FRAME["origin_y_m"],
            "rows": FRAME["rows"],
            "cols": FRAME["cols"],
            "layers": {"elevation": ground.tolist()},
        }
        (tmp_path / "heap1-map.json").write_text(json.dumps(spec))
        publisher = real_ros1.node(
            "publish_map", "/heap1/excavator/elevation_map", str(tmp_path / "heap1-map.json")
        )
        sent = f"/v1/sites/{SITE}/machines/heap1/surveys"
        assert wait_until(lambda: len(c.get(sent).json()) == 1, deadline_s=30)
        survey = c.get(f"/v1/sites/{SITE}/surveys/{c.get(sent).json()[0]}").json()
        assert survey["source"] == "excavator" and survey["input_format"] == "ros"
        assert c.get(f"/v1/sites/{SITE}/machines/heap2/surveys").json() == []
        ros = c.get("/readyz").json()["checks"]["ros"]
        assert ros["ok"] and set(ros["machines"]) == {"heap1", "heap2"}
        assert ros["machines"]["heap1"]["design_id"] == design_a
    finally:
        if publisher is not None:
            _end(publisher)
        for node in nodes.values():
            _end(node)
        service.stop()
