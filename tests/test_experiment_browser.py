"""An observer in headless chromium: instructions, practice, a block with Q/P key presses, then a resume.

Every key press must be in the database as it is made; closing the browser
mid-block and opening the link again must lose no answer and repeat none.
"""

from __future__ import annotations

import time

import pytest
from sqlalchemy import select

from slabfit.service.database import Response, connect
from tests.test_experiment_service import _create, _observers, service, key  # noqa: F401 (fixtures)
from tests.test_service_browser import browser  # noqa: F401 (fixture)
from tests.experiment_harness import known_stimuli


def _positions(svc, observer_id):
    engine, sessions = connect(svc.settings.database_url)
    try:
        with sessions() as s:
            return [(r.position, r.key) for r in s.scalars(
                select(Response).where(Response.observer_id == observer_id).order_by(Response.position))]
    finally:
        engine.dispose()


def _wait(predicate, timeout_s=30.0, what="condition"):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out waiting for {what}")
        time.sleep(0.05)


def _answer(driver, key_name, counter=None):
    """Press Q or P once the trial is on screen and keys are accepted."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    _wait(lambda: driver.execute_script("return accepting === true"), what="a trial on screen")
    if counter is not None:
        assert driver.find_element(By.ID, "counter").text == counter
    shown = driver.execute_script("return current.position")
    ActionChains(driver).send_keys(key_name).perform()
    # taken: the page has moved on (another trial, or a rest/end screen); polling `accepting` alone
    # could miss a fast answer-and-next-trial cycle
    _wait(lambda: driver.execute_script("return state.next_position > arguments[0]", shown),
          what="the key to be taken")


def _space(driver):
    from selenium.webdriver.common.action_chains import ActionChains

    ActionChains(driver).send_keys(" ").perform()


def test_observer_runs_practice_and_a_block_and_resumes_without_loss(browser, service, key):  # noqa: F811
    from selenium.webdriver.common.by import By

    exp = _create(service, known_stimuli(6), observers=1, trials_per_observer=20, practice_trials=4,
                  block_size=8, seed=5)
    with service.client(key) as c:
        oid = _observers(c, exp)[0]["observer_id"]
    url = f"{service.url}/observe/{oid}"
    browser.get(url)
    _wait(lambda: browser.find_elements(By.ID, "instructions"), what="the instructions")
    assert "Press Q for left and P for right" in browser.page_source
    # a key before the trial is shown is ignored
    from selenium.webdriver.common.action_chains import ActionChains

    ActionChains(browser).send_keys("q").perform()
    assert _positions(service, oid) == []
    _space(browser)
    keys = ["q", "p", "p", "q"]
    for n, k in enumerate(keys):  # practice
        _answer(browser, k, counter=f"practice {n + 1} / 4")
        _wait(lambda: len(_positions(service, oid)) == n + 1, what=f"answer {n} saved")
    _wait(lambda: browser.find_elements(By.ID, "practice_done"), what="the end of practice")
    _space(browser)
    block = ["p", "q"] * 4
    for n, k in enumerate(block):  # the first block of 8
        _answer(browser, k, counter="block 1 / 3")
        _wait(lambda: len(_positions(service, oid)) == 4 + n + 1, what="block answer saved")
    _wait(lambda: browser.find_elements(By.ID, "rest"), what="the rest screen")
    assert "Block 1 of 3 done" in browser.find_element(By.ID, "rest").text
    assert _positions(service, oid) == list(enumerate(keys + block))
    _space(browser)
    for k in ("q", "q", "p"):  # three answers into block 2, then the browser is closed
        _answer(browser, k)
    _wait(lambda: len(_positions(service, oid)) == 15, what="block-2 answers saved")
    browser.get("about:blank")
    browser.get(url)  # the observer comes back
    _wait(lambda: browser.find_elements(By.ID, "welcome_back"), what="the welcome-back screen")
    assert "answered 15 of 24" in browser.find_element(By.ID, "screen").text
    _space(browser)
    for k in ("p",) * 5:  # the rest of block 2
        _answer(browser, k, counter="block 2 / 3")
    _wait(lambda: browser.find_elements(By.ID, "rest"), what="the second rest screen")
    _space(browser)
    for k in ("p",) * 4:  # block 3
        _answer(browser, k, counter="block 3 / 3")
    _wait(lambda: browser.find_elements(By.ID, "finished"), what="the end", timeout_s=60)
    stored = _positions(service, oid)
    assert [p for p, _ in stored] == list(range(24))  # nothing lost, nothing twice
    assert [k for _, k in stored] == keys + block + ["q", "q", "p"] + ["p"] * 9
    with service.client(key) as c:
        assert c.get(f"/api/observe/{oid}/state").json()["done"] is True
