"""The command line as a pipeline sees it: files, exit codes, stdout and stderr."""
import json


from shared import ARM, REPO  # noqa: F401
from shared import invoke as cli


def test_info_text_and_json():
    r = cli("info", ARM)
    assert r.returncode == 0 and "skin 0 'arm': 3 joints" in r.stdout and "STEP" in r.stdout
    r = cli("info", ARM, "--json")
    s = json.loads(r.stdout)
    assert [a["name"] for a in s["animations"]] == ["bend", "wave"]
    ch = s["animations"][0]["channels"][0]
    assert ch == {"node": 1, "node_name": "elbow", "path": "rotation", "interpolation": "LINEAR", "keys": 3,
                  "first": 0.0, "last": 1.0, "pointer": None}

