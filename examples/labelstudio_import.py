"""Load a cornermine export into Label Studio through its REST API (standard library only).

    python examples/labelstudio_import.py DEST --url http://localhost:8080 --token TOKEN

Label Studio must serve local files with the export folder as document root:

    LABEL_STUDIO_LOCAL_FILES_SERVING_ENABLED=true \\
    LABEL_STUDIO_LOCAL_FILES_DOCUMENT_ROOT=DEST label-studio start

The script then does what the manual steps in docs/labelling.md do: it creates a project
with ``DEST/labelstudio/config.xml`` as labelling interface (or uses ``--project ID``),
adds a Local Storage at ``DEST/clips`` (Label Studio refuses one at the document root
itself), imports ``DEST/labelstudio/tasks.json`` with its predictions, and fetches the
first clip back through ``/data/local-files/`` to prove that the videos play. The storage
is not synced: the tasks are imported from tasks.json, and a sync would add one more,
unannotated task per clip.

``--token`` takes a personal access token (Label Studio 1.17+: *Account & Settings ->
Personal Access Token*; exchanged for an access token at ``/api/token/refresh``) or a
legacy API token. ``--server-dest`` is DEST as the Label Studio server sees it, when it
runs elsewhere (a container with DEST mounted at another path). Exit codes: 0 done,
1 Label Studio refused a step (its answer is printed), 2 bad arguments or files.
"""

from __future__ import annotations

import argparse
import json
import sys
import urllib.error
import urllib.request
from pathlib import Path


class Refused(Exception):
    """Label Studio answered a request with an error status."""


def _request(url: str, headers: dict, body=None, method: str | None = None) -> tuple[int, bytes]:
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, method=method or ("POST" if data else "GET"),
                                 headers={**headers, "Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=120) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        raise Refused(f"{req.method} {url}: HTTP {e.code}: {e.read().decode(errors='replace')[:500]}") from None
    except urllib.error.URLError as e:
        raise Refused(f"{req.method} {url}: {e.reason}") from None


def auth_headers(url: str, token: str) -> dict:
    """A personal access token (a JWT: three dot-separated parts) is refreshed into a
    Bearer access token; anything else is sent as a legacy ``Token``."""
    if token.count(".") == 2:
        _, body = _request(f"{url}/api/token/refresh", {}, {"refresh": token})
        return {"Authorization": f"Bearer {json.loads(body)['access']}"}
    return {"Authorization": f"Token {token}"}


def load_export(dest: Path) -> tuple[str, list]:
    """(labelling config, tasks) of an export made with ``--format labelstudio``."""
    folder = dest / "labelstudio"
    if not (folder / "tasks.json").is_file() or not (folder / "config.xml").is_file():
        raise FileNotFoundError(f"{folder} has no tasks.json and config.xml; "
                                "run `cornermine export ... --format labelstudio` first")
    return (folder / "config.xml").read_text(encoding="utf-8"), \
        json.loads((folder / "tasks.json").read_text(encoding="utf-8"))


def import_export(url: str, token: str, dest: Path, server_dest: str, title: str,
                  project: int | None = None) -> dict:
    """Create (or reuse) the project, add the clips' Local Storage, import the tasks;
    returns {project, tasks, predictions, clip_bytes}."""
    config, tasks = load_export(dest)
    headers = auth_headers(url, token)
    if project is None:
        _, body = _request(f"{url}/api/projects", headers, {"title": title, "label_config": config})
        project = json.loads(body)["id"]
    _request(f"{url}/api/storages/localfiles", headers,
             {"project": project, "title": f"{title} clips", "path": f"{server_dest.rstrip('/')}/clips",
              "use_blob_urls": True, "regex_filter": r".*\.mp4"})
    _, body = _request(f"{url}/api/projects/{project}/import", headers, tasks)
    done = json.loads(body)
    clip = 0
    if tasks:
        _, data = _request(url + tasks[0]["data"]["video"], headers)
        clip = len(data)
    return {"project": project, "tasks": int(done.get("task_count", 0)),
            "predictions": int(done.get("prediction_count", 0)), "clip_bytes": clip}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dest", type=Path, help="the export folder (cornermine export --dest)")
    ap.add_argument("--url", required=True, help="Label Studio, e.g. http://localhost:8080")
    ap.add_argument("--token", required=True, help="personal access token or legacy API token")
    ap.add_argument("--title", default=None, help="project title (default: the folder's name)")
    ap.add_argument("--project", type=int, default=None, help="import into this project instead")
    ap.add_argument("--server-dest", default=None,
                    help="DEST as the server sees it (default: DEST, absolute)")
    args = ap.parse_args(argv)
    dest = args.dest.resolve()
    try:
        done = import_export(args.url.rstrip("/"), args.token, dest, args.server_dest or str(dest),
                             args.title or dest.name, args.project)
    except FileNotFoundError as e:
        print(f"labelstudio_import: {e}", file=sys.stderr)
        return 2
    except Refused as e:
        print(f"labelstudio_import: Label Studio refused: {e}", file=sys.stderr)
        return 1
    print(f"project {done['project']}: {done['tasks']} task(s), {done['predictions']} "
          f"prediction(s) imported; first clip served ({done['clip_bytes']} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
