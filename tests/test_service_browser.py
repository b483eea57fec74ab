"""A technician in a real browser (Debian's headless chromium): sign in, upload a DNG, read the report.

``setup.sh`` installs chromium and chromium-driver; without them (another
system) the test is skipped and says why.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import pytest

from tests.service_harness import SAMPLES, Service, tiny_settings

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"


@pytest.fixture
def browser():
    if not (Path(CHROMIUM).exists() and Path(CHROMEDRIVER).exists()):
        pytest.skip("chromium and chromium-driver are not installed (setup.sh installs them on Debian)")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service as DriverService

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    profile = tempfile.mkdtemp(prefix="slabfit-chromium-")
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                 "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", f"--user-data-dir={profile}"):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=DriverService(executable_path=CHROMEDRIVER), options=options)
    driver.set_page_load_timeout(60)
    yield driver
    driver.quit()
    shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture
def service(tmp_path):
    svc = Service(tiny_settings(tmp_path / "data")).start_web()
    svc.start_worker()
    yield svc
    svc.close()


def test_technician_uploads_a_dng_and_sees_the_report_with_contours(browser, service):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as ec
    from selenium.webdriver.support.ui import WebDriverWait

    key = service.new_key("Soap lab")
    wait = WebDriverWait(browser, 240)
    browser.get(service.url + "/")
    assert "sign in" in browser.title  # no key yet: the sign-in page
    browser.find_element(By.ID, "api_key").send_keys("sfk_wrong")
    browser.find_element(By.ID, "sign_in").click()
    # the answer is a new page: wait for it (a loaded machine answers after the click returns)
    wait.until(lambda driver: "not valid" in driver.page_source)
    browser.find_element(By.ID, "api_key").send_keys(key)
    browser.find_element(By.ID, "sign_in").click()
    wait.until(ec.presence_of_element_located((By.ID, "photo")))
    assert "Soap lab" in browser.page_source
    browser.find_element(By.ID, "photo").send_keys(str(SAMPLES / "soap_hg.dng"))
    browser.find_element(By.ID, "sidecar").send_keys(str(SAMPLES / "soap_hg.json"))
    browser.find_element(By.ID, "upload").click()
    wait.until(ec.text_to_be_present_in_element((By.ID, "state"), "done"))
    assert "Best fit hg:" in browser.find_element(By.ID, "summary").text
    browser.find_element(By.ID, "report_link").click()
    wait.until(ec.presence_of_element_located((By.TAG_NAME, "h1")))
    assert "slabfit report: soap_hg.dng" in browser.find_element(By.TAG_NAME, "h1").text
    picture = browser.find_element(By.CSS_SELECTOR, "img[alt^='contours, entry point']")
    assert browser.execute_script("return arguments[0].complete && arguments[0].naturalWidth", picture) > 200
    browser.get(service.url + "/")  # the list shows the fitted acquisition
    table = browser.find_element(By.ID, "acquisitions").text
    assert "soap_hg.dng" in table and ("teardrop" in table or "apple" in table)
