"""The web app: its API contract, the pages in a real browser, load and a crash of the server."""

import shutil
import sqlite3
import threading
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from eqa.web.app import create_app
from eqa.web.load import Server, drive_many, recorded_actions
from eqa.web.service import DriveService

ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture()
def data(tiny, tmp_path):
    """A fresh copy of the tiny dataset (its own demos.sqlite)."""
    out = tmp_path / "data"
    shutil.copytree(tiny, out, ignore=shutil.ignore_patterns("demos.sqlite*"))
    return out


@pytest.fixture()
def client(data):
    drive = DriveService(data, test_mode=True)
    with TestClient(create_app(drive)) as c:
        yield c, drive
    drive.close()


def rows(db: Path, sql: str) -> list:
    con = sqlite3.connect(db)
    try:
        return con.execute(sql).fetchall()
    finally:
        con.close()


def test_the_api_refuses_bad_requests_and_writes_nothing(client, data):
    c, drive = client
    ep = c.post("/api/episodes", json={"operator": "ann", "split": "test"}).json()
    url = f"/api/episodes/{ep['episode_id']}"
    auth = {"Authorization": f"Bearer {ep['token']}"}
    assert ep["actions_left"] == 100 and ep["frame"].startswith("data:image/png;base64,")
    db = data / "demos.sqlite"
    for body, headers, status in [
        ({"action": "forward"}, {}, 401),  # no token
        ({"action": "forward"}, {"Authorization": "Bearer not-the-token"}, 403),
        ({"action": "jump"}, auth, 422),
        ({"action": "forward", "extra": 1}, auth, 422),
        ("not json", auth, 422),
    ]:
        kw = {"json": body} if isinstance(body, dict) else {"content": body}
        assert c.post(url + "/act", headers=headers, **kw).status_code == status
    assert rows(db, "SELECT COUNT(*) FROM actions") == [(0,)]
    # Another operator's token does not open this episode.
    other = c.post("/api/episodes", json={"operator": "bob", "split": "test"}).json()
    bad = {"Authorization": f"Bearer {other['token']}"}
    assert c.get(url, headers=bad).status_code == 403
    assert c.post(url + "/answer", headers=auth, json={"answer": "x"}).status_code == 409
    # Operator names are checked; bodies are bounded.
    assert (
        c.post("/api/episodes", json={"operator": "<script>", "split": "test"}).status_code == 422
    )
    big = {"operator": "x" * 5000, "split": "test"}
    assert c.post("/api/episodes", json=big).status_code == 413
    # Act to the end: forward, left, stop; then acting is refused (409).
    for a in ("forward", "left", "stop"):
        r = c.post(url + "/act", headers=auth, json={"action": a})
        assert r.status_code == 200
    assert r.json()["done"] and r.json()["actions_left"] == 97
    assert c.post(url + "/act", headers=auth, json={"action": "forward"}).status_code == 409
    state = c.get(url, headers=auth).json()
    assert state["done"] and "result" not in state
    assert (
        c.post(url + "/answer", headers=auth, json={"answer": "no such answer"}).status_code == 422
    )
    res = c.post(url + "/answer", headers=auth, json={"answer": state["answers"][0]}).json()
    assert res["correct"] == (state["answers"][0] == res["truth"])
    assert res["map"].startswith("data:image/png") and res["actions"] == 3
    assert c.post(url + "/answer", headers=auth, json={"answer": res["truth"]}).status_code == 409
    got = rows(
        db, f"SELECT step, action, collision FROM actions WHERE episode = '{ep['episode_id']}'"
    )
    assert [g[:2] for g in got] == [(0, 0), (1, 1), (2, 3)]
    assert rows(
        db, "SELECT answer, test, ended IS NOT NULL FROM episodes WHERE operator='ann'"
    ) == [(state["answers"][0], 1, 1)]


def test_episodes_are_balanced_and_never_twice_the_same_to_one_operator(client):
    c, drive = client
    tasks = drive.tasks("test")
    seen = []
    for _ in range(len(tasks)):
        seen.append(c.post("/api/episodes", json={"operator": "ann", "split": "test"}).json())
    got = [(e["question_id"], e["spawn"]) for e in seen]
    assert len(set(got)) == len(tasks)  # every task once, none twice
    assert c.post("/api/episodes", json={"operator": "ann", "split": "test"}).status_code == 409
    # A second operator gets the least-covered ones first: all have one episode, so any; a
    # third operator then gets a task nobody but ann had, not bob's.
    bob = c.post("/api/episodes", json={"operator": "bob", "split": "test"}).json()
    cid = c.post("/api/episodes", json={"operator": "cid", "split": "test"}).json()
    assert (bob["question_id"], bob["spawn"]) != (cid["question_id"], cid["spawn"])


def test_the_viewer_replays_a_recorded_episode_from_its_own_spawn(client):
    c, drive = client
    ep = c.post("/api/episodes", json={"operator": "ann", "split": "test"}).json()
    auth = {"Authorization": f"Bearer {ep['token']}"}
    for a in ("forward", "left", "stop"):
        c.post(f"/api/episodes/{ep['episode_id']}/act", headers=auth, json={"action": a})
    listed = c.get("/api/humans", params={"question": ep["question_id"]}).json()
    assert [(e["episode"], e["test"]) for e in listed] == [(ep["episode_id"], True)]
    q = {"question": ep["question_id"], "row": "HumanNav", "episode": ep["episode_id"]}
    w = c.get("/api/watch", params={**q, "spawn": ep["spawn"]})
    assert w.status_code == 200, w.text
    assert w.json()["actions"] == ["forward", "left", "stop"] and w.json()["operator"] == "ann"
    other = next(sp for sp in ("T10", "T30", "T50") if sp != ep["spawn"])
    assert c.get("/api/watch", params={**q, "spawn": other}).status_code == 404


def test_the_viewer_shows_the_modular_navigator(client):
    c, drive = client
    q = drive.tasks("test")[0]
    moves = {"forward", "left", "right", "stop"}
    w = c.get("/api/watch", params={"question": q[0], "spawn": q[1], "row": "Modular-True"})
    assert w.status_code == 200, w.text
    assert w.json()["actions"] and set(w.json()["actions"]) <= moves
    # The shipped run has perception.pt, so the look row is offered and can be watched.
    assert "LSTM+Q-PPO+Look" in c.get("/api/rows").json()
    w = c.get("/api/watch", params={"question": q[0], "spawn": q[1], "row": "LSTM+Q-PPO+Look"})
    assert w.status_code == 200, w.text
    assert w.json()["actions"] and set(w.json()["actions"]) <= moves


def test_eval_counts_people_but_not_tests(data, tiny_run):
    from eqa.evaluate.nav import eval_nav

    for test_mode, name in ((False, "ann"), (True, "robot")):
        drive = DriveService(data, test_mode=test_mode)
        ep = drive.start(name, "test")
        for a in ("forward", "stop"):
            drive.act(ep["episode_id"], ep["token"], a)
        drive.answer(ep["episode_id"], ep["token"], ep["answers"][0])
        drive.close()
    res = eval_nav(data, tiny_run, "test", rows=["HumanNav"], workers=1)
    cells = res["rows"]["HumanNav"]
    assert sum(c["n"] for c in cells.values()) == 1  # the test suite's episode is not counted
    (cell,) = cells.values()
    assert cell["operators"] == 1 and cell["human_answered"] == 1
    assert cell["human_accuracy"] in (0.0, 1.0) and cell["stop"] == 1.0


# -- in a real browser ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def server(tiny, tmp_path_factory):
    work = tmp_path_factory.mktemp("web") / "data"
    shutil.copytree(tiny, work, ignore=shutil.ignore_patterns("demos.sqlite*"))
    s = Server(work)
    yield s, work
    s.stop()


@pytest.fixture(scope="module")
def browser():
    if CHROMIUM is None:
        pytest.fail(
            "Debian's chromium is missing: `make test` installs it (apt-get install chromium)"
        )
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"], headless=True)
        yield b
        b.close()


def expect(locator):
    from playwright.sync_api import expect as pw_expect

    return pw_expect(locator)


def shot(page, name: str) -> None:
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / f"{name}.png"), full_page=True)


def test_a_person_drives_an_episode_with_the_keys_and_answers(server, browser):
    s, work = server
    page = browser.new_page()
    page.goto(s.url + "/")
    page.fill("#operator", "kim")
    page.click("#begin")
    page.wait_for_selector("#drive:not(.hidden)")
    assert page.text_content("#status") == "100 actions left"
    first = page.get_attribute("#frame", "src")
    for key in ("ArrowUp", "ArrowUp", "ArrowLeft", "d", "w"):
        left = int(page.get_attribute("#frame", "data-left"))
        page.keyboard.press(key)
        expect(page.locator("#frame")).to_have_attribute("data-left", str(left - 1))
    assert page.get_attribute("#frame", "src") != first  # the view moved
    shot(page, "drive")
    page.keyboard.press(" ")
    page.wait_for_selector("#answer:not(.hidden) button")
    (ep,) = rows(
        work / "demos.sqlite",
        "SELECT id, ended IS NOT NULL, test FROM episodes WHERE operator='kim'",
    )
    assert ep[1:] == (1, 1)
    acts = rows(
        work / "demos.sqlite",
        f"SELECT step, action FROM actions WHERE episode='{ep[0]}' ORDER BY step",
    )
    assert acts == [(0, 0), (1, 0), (2, 1), (3, 2), (4, 0), (5, 3)]
    # Answer from the list: the result page shows the verdict and the map with both paths.
    choice = page.text_content("#answers button")
    page.click("#answers button")
    page.wait_for_selector("#result:not(.hidden)")
    assert page.text_content("#verdict").startswith(("Right", "Wrong"))
    assert page.get_attribute("#map", "src").startswith("data:image/png")
    assert page.locator("#map").evaluate("img => img.naturalWidth") > 100
    shot(page, "result")
    assert rows(work / "demos.sqlite", f"SELECT answer FROM episodes WHERE id='{ep[0]}'") == [
        (choice,)
    ]
    page.close()


def test_a_reopened_page_continues_its_episode(server, browser):
    s, work = server
    page = browser.new_page()
    page.goto(s.url + "/")
    page.fill("#operator", "lee")
    page.click("#begin")
    page.wait_for_selector("#drive:not(.hidden)")
    for _ in range(2):
        left = int(page.get_attribute("#frame", "data-left"))
        page.click("#b-forward")
        expect(page.locator("#frame")).to_have_attribute("data-left", str(left - 1))
    question = page.text_content("#question")
    page.reload()
    page.wait_for_selector("#drive:not(.hidden)")
    assert page.text_content("#question") == question
    assert page.text_content("#status") == "98 actions left"
    page.close()


def test_the_viewer_replays_a_shipped_navigators_episode(server, browser):
    s, _ = server
    q = httpx.get(s.url + "/api/questions").json()[0]
    page = browser.new_page()
    page.goto(f"{s.url}/watch?question={q['id']}&spawn={q['spawns'][-1]}&row=PACMAN-RL%2BQ")
    page.wait_for_selector("#view:not(.hidden)", timeout=120_000)
    assert q["question"] in page.text_content("#question")
    assert page.locator("#answers tr").count() == 5
    assert page.locator("#attention img").count() == 5
    src0 = page.get_attribute("#frame", "src")
    assert page.get_attribute("#frame", "data-step") == "0"
    page.click("#next")
    assert page.get_attribute("#frame", "data-step") == "1"
    assert page.text_content("#step").startswith("step 1 / ")
    shot(page, "watch")
    if page.get_attribute("#frame", "src") == src0:  # a first action that turns still changes it
        pytest.fail("the frame did not change between steps")
    page.close()


# -- load and a crash ----------------------------------------------------------------------------


def test_twenty_operators_then_a_kill_9_loses_nothing_acknowledged(tiny, tmp_path):
    work = tmp_path / "data"
    shutil.copytree(tiny, work, ignore=shutil.ignore_patterns("demos.sqlite*"))
    server = Server(work)
    stop = threading.Event()

    # Kill the server once about a third of the actions are acknowledged.
    def watchdog():
        while not stop.is_set():
            done = (
                recorded_actions(work / "demos.sqlite") if (work / "demos.sqlite").exists() else {}
            )
            if sum(done.values()) >= 20 * 30:
                stop.set()
                server.kill()
            stop.wait(0.05)

    w = threading.Thread(target=watchdog)
    w.start()
    try:
        run = drive_many(server.url, 20, 100, stop_event=stop)
    finally:
        stop.set()
        w.join()
        server.kill()
    assert not any(code >= 500 for code in run["statuses"]), run["statuses"]
    on_disk = recorded_actions(work / "demos.sqlite")
    assert run["acked"] and all(on_disk.get(e, 0) >= n for e, n in run["acked"].items())
    # Restarted, every operator finishes the episode where the server left it.
    server = Server(work)
    try:
        rest = drive_many(server.url, 20, 100, episodes=run["episodes"], seed=1)
    finally:
        server.stop()
    assert set(rest["statuses"]) == {200}, rest["statuses"]
    final = recorded_actions(work / "demos.sqlite")
    assert len(final) == 20 and set(final.values()) == {100}
