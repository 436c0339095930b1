"""`oar view`'s page in a real browser: headless Chromium (the system's package) driven by playwright, the page
opened from file:// with every network request refused."""
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from test_view import rows, scene_of
from tiny_dataset import RESCAN

from oar_data.vocab import DIRECTIONAL
from pipelines.graphs.graph_format import predicted_rows, read_h5_items
from pipelines.view import ViewConfig, run

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run"]
INSTALL = "apt-get install -y chromium (Debian's package), then pip install -e '.[test]' (playwright)"


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api", reason=f"oar view's browser tests need playwright: {INSTALL}")
    if not Path(CHROMIUM).is_file():
        pytest.skip(f"oar view's browser tests need Chromium at {CHROMIUM}: {INSTALL}")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        yield b
        b.close()


class Page:
    """One page opened from disk: ``errors`` collects console errors and uncaught exceptions, ``requests`` every
    request that is not of a local file (each refused)."""

    def __init__(self, browser, html: Path):
        self.context = browser.new_context(viewport={"width": 1280, "height": 800})
        self.errors, self.requests = [], []
        self.context.route("**/*", self._route)
        self.page = self.context.new_page()
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.goto(html.resolve().as_uri())
        self.page.wait_for_selector("body[data-ready='1'] #plot canvas")
        self.page.wait_for_timeout(300)  # the first WebGL frame

    def _route(self, route):
        if route.request.url.startswith("file://"):
            route.continue_()
        else:
            self.requests.append(route.request.url)
            route.abort()

    def listed(self, selector: str = "#relations li") -> list[dict]:
        return self.page.eval_on_selector_all(selector, "els => els.map(e => ({...e.dataset}))")

    def set(self, selector: str, value) -> None:
        self.page.fill(selector, str(value))  # sets a range input's value and fires its input event

    def close(self) -> None:
        self.context.close()


@pytest.fixture(scope="module")
def predicted_page(predicted, tmp_path_factory):
    return run(ViewConfig(input=str(predicted), out=str(tmp_path_factory.mktemp("page") / "view.html")))["html"]


def test_the_page_opens_offline_draws_the_scene_and_logs_no_error(browser, predicted_page):
    import matplotlib.image

    p = Page(browser, Path(predicted_page))
    try:
        shot = matplotlib.image.imread(io.BytesIO(p.page.locator("#plot").screenshot()), format="png")[..., :3]
        colours = p.page.eval_on_selector_all("#object-select option[data-colour]",
                                              "els => els.map(e => e.dataset.colour)")
        rgb = np.array([[int(c[i:i + 2], 16) for i in (1, 3, 5)] for c in colours]) / 255
        drawn = (np.abs(shot[:, :, None] - rgb).max(axis=3) < 0.04).sum(axis=(0, 1))  # pixels of each object's colour
        assert drawn.sum() > 500, f"{int(drawn.sum())} pixels of the objects' colours: their points are not drawn"
        assert (drawn > 20).sum() >= 3  # several objects' points
        assert p.requests == [] and p.errors == []
    finally:
        p.close()


def _directional_rows(item: dict, relationships, threshold: float) -> list[tuple]:
    """What graph.json lists at ``threshold`` (graph_format.predicted_rows), its directional rows."""
    return sorted((s, o, name) for s, o, _, name, _ in predicted_rows(item, relationships, threshold)
                  if name in DIRECTIONAL)


def test_the_yaw_control_lists_the_directional_relations_of_graph_json_for_that_yaw(browser, predicted,
                                                                                    predicted_page):
    entries = sorted(json.loads((predicted / "graph.json").read_text())["scans"],
                     key=lambda e: e["observer"]["yaw_deg"])  # the control runs through the yaws in order
    items = [read_h5_items(predicted / "graph.h5", e["frame"])[0] for e in entries]
    relationships = scene_of(Path(predicted_page).read_text())["predicates"]
    relationships = ["none", *relationships]
    # A threshold at which the frames' directional rows differ most (a tiny model's scores vary little with θ).
    spread = max(np.arange(5, 99) / 100, key=lambda t: len({tuple(_directional_rows(it, relationships, t))
                                                             for it in items}))
    p = Page(browser, Path(predicted_page))
    try:
        for threshold in (None, round(float(spread), 2)):
            seen = []
            if threshold is not None:
                p.set("#threshold", threshold)
            for k, (entry, item) in enumerate(zip(entries, items)):
                p.set("#yaw", k)
                assert f"ψ = {entry['observer']['yaw_deg']:g}°" in p.page.text_content("#yaw-label")
                got = sorted((int(r["s"]), int(r["o"]), r["predicate"]) for r in p.listed()
                             if r["kind"] == "directional")
                if threshold is None:  # the file's threshold: graph.json's own rows
                    want = sorted((s, o, name) for s, o, _, name, _ in entry["relationships"] if name in DIRECTIONAL)
                else:
                    want = _directional_rows(item, relationships, threshold)
                assert got == want, (threshold, entry["observer"]["yaw_deg"])
                seen.append(tuple(got))
        assert len(set(seen)) > 1  # turning the observer changed what is left, right, in front and behind
        assert p.errors == []
    finally:
        p.close()


def test_the_threshold_hides_relations_below_it_and_an_object_lists_its_own(browser, predicted_page):
    scene = scene_of(Path(predicted_page).read_text())
    p = Page(browser, Path(predicted_page))
    try:
        first = scene["frames"][int(np.argmin([f["yaw"] for f in scene["frames"]]))]
        at_file = p.listed()
        assert len(at_file) == sum(q > 5000 for *_, q, _ in rows(scene, first))  # graph.json's threshold, 0.5
        for t in (0.52, 0.6):
            p.set("#threshold", t)
            shown = p.listed()
            assert all(float(r["score"]) > t for r in shown)
            assert len(shown) == sum(q > t * 10_000 for *_, q, _ in rows(scene, first))
        assert len(shown) < len(at_file)
        p.set("#threshold", 0.5)
        assert p.listed() == at_file
        column = next(int(k) for k in scene["directional"] if p.page.locator(f"#pred-{k}").count())
        p.page.click("#predicates summary")  # the predicate filter opens
        p.page.uncheck(f"#pred-{column}")
        assert [r for r in p.listed() if r["predicate"] == scene["predicates"][column]] == []
        p.page.check(f"#pred-{column}")
        p.page.select_option("#object-select", value="1")  # what a click on the object's points selects
        own = p.listed("#object-relations li")
        want = [r for r in at_file if str(scene["objects"][1]["id"]) in (r["s"], r["o"])]
        assert sorted(map(str, own)) == sorted(map(str, want)) and want
        assert p.errors == []
    finally:
        p.close()


def test_an_export_page_marks_predictions_correct_wrong_and_missed(browser, exported, tmp_path):
    html = Path(run(ViewConfig(input=str(exported), out=str(tmp_path / "view.html"), scan=RESCAN))["html"])
    scene = scene_of(html.read_text())
    p = Page(browser, html)
    try:
        ids = [o["id"] for o in scene["objects"]]
        frame = scene["frames"][int(np.argmin([f["yaw"] for f in scene["frames"]]))]
        t = round(scene["threshold"] * 10_000)
        want = {}
        for s, o, c, q, gt in rows(scene, frame):
            state = ("correct" if gt else "wrong") if q > t else ("missed" if gt else None)
            if state:
                want[(str(ids[s]), str(ids[o]), scene["predicates"][c])] = state
        got = {(r["s"], r["o"], r["predicate"]): r["state"] for r in p.listed()}
        assert got == want and "missed" in got.values()
        assert p.errors == [] and p.requests == []
    finally:
        p.close()



def test_a_click_on_an_objects_points_lists_its_relations(browser, predicted_page):
    import matplotlib.image

    scene = scene_of(Path(predicted_page).read_text())
    k = 2
    p = Page(browser, Path(predicted_page))
    try:
        colour = p.page.get_attribute(f"#object-select option[value='{k}']", "data-colour")
        shot = matplotlib.image.imread(io.BytesIO(p.page.locator("#plot").screenshot()), format="png")[..., :3]
        rgb = np.array([int(colour[i:i + 2], 16) for i in (1, 3, 5)]) / 255
        ys, xs = np.nonzero(np.abs(shot - rgb).max(axis=2) < 0.04)
        assert len(ys), f"no pixel of object {k}'s colour {colour}"
        box = p.page.locator("#plot").bounding_box()
        for y, x in list(zip(ys.tolist(), xs.tolist()))[:10]:
            p.page.mouse.click(box["x"] + x, box["y"] + y)
            if p.page.locator("#object .selected").count():
                break
        assert p.page.text_content("#object .selected") == scene["frames"][0]["labels"][k][0].split("\n")[0]
        own = p.listed("#object-relations li")
        assert own and all(str(scene["objects"][k]["id"]) in (r["s"], r["o"]) for r in own)
        assert p.errors == []
    finally:
        p.close()


# ------------------------------------------------------------------------- strings from files, in the page
HOSTILE_SCAN = "</title><script>window.__pwned=1</script>"
HOSTILE_CLASS = "<!--<script>"  # into the JSON script element unescaped: the HTML double-escape state
HOSTILE_OTHER = "\"'><img src=x onerror=window.__pwned=3>&amp;\u2028\u2029</script><script>window.__pwned=4</script>"


def hostile_predict_folder(predicted: Path, out: Path, scan: str | None, classes: tuple[str, ...],
                           predicate: str | None) -> Path:
    """A copy of an `oar predict` folder with ``scan`` as its scan id, ``classes`` as its first objects' class
    names and ``predicate`` in place of its last non-directional predicate (None: kept)."""
    import h5py

    folder = Path(shutil.copytree(predicted, out))
    graph = json.loads((folder / "graph.json").read_text())
    for entry in graph["scans"]:
        entry["scan"] = scan or entry["scan"]
        for key, name in zip(sorted(entry["objects"]), classes):
            entry["objects"][key] = entry["object_classes"][key] = name
    (folder / "graph.json").write_text(json.dumps(graph))
    if predicate is not None:
        with h5py.File(folder / "graph.h5", "r+") as f:
            relationships = [str(r) for r in f.attrs["relationships"]]
            k = max(k for k in range(1, len(relationships)) if relationships[k] not in DIRECTIONAL)
            relationships[k] = predicate
            f.attrs["relationships"] = relationships
    return folder


@pytest.mark.parametrize("scan, classes, predicate", [
    (HOSTILE_SCAN, (), None),                                   # a scan id closing <title>
    (None, (HOSTILE_CLASS,), None),                             # a class name opening a comment and a script
    (None, (), HOSTILE_CLASS + HOSTILE_OTHER),                  # a predicate name closing the JSON's script
    (None, (HOSTILE_OTHER, "&lt;b&gt;"), None),                 # quotes, an element, entities, U+2028 / U+2029
    (HOSTILE_SCAN, (HOSTILE_CLASS, HOSTILE_OTHER), HOSTILE_OTHER),
], ids=["scan", "class", "predicate", "class-other", "all"])
def test_markup_in_scan_class_and_predicate_names_is_shown_as_text_and_never_runs(browser, predicted, tmp_path,
                                                                                  scan, classes, predicate):
    folder = hostile_predict_folder(predicted, tmp_path / "p", scan, classes, predicate)
    html = Path(run(ViewConfig(input=str(folder), out=str(tmp_path / "view.html")))["html"])
    shown_scan = scan or json.loads((predicted / "graph.json").read_text())["scans"][0]["scan"]
    p = Page(browser, html)  # waits for the page's script to have drawn the scene
    try:
        assert p.page.evaluate("window.__pwned") is None  # the canary: no injected script ran
        assert p.page.title() == f"{shown_scan}: oar predict"
        assert p.page.text_content("#side h1") == shown_scan
        options = p.page.eval_on_selector_all("#object-select option", "els => els.map(e => e.textContent)")
        assert all(any(o.startswith(name + " [") for o in options) for name in classes)
        labels = p.page.eval_on_selector_all("#predicates label", "els => els.map(e => e.textContent)")
        assert predicate is None or predicate in labels
        assert p.page.locator("img").count() == 0 and p.page.locator("script").count() == 3
        assert p.errors == [] and p.requests == []
    finally:
        p.close()
