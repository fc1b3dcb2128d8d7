"""The annotator's door: what a hostile web page, a rebinding name and malformed requests get.

Each request goes over a real socket to the real server (in a thread); every refusal must
leave the saved annotations as they were, print one line, and never a traceback.
"""

import json
import socket

import pytest

from usdsprite.core.skeleton import HUMAN15


def joints_doc(frame=1001, x=100.0):
    return {"frame": frame, "joints": {n: [x + 10 * i, 50.0 + 5 * i] for i, n in enumerate(HUMAN15.names)}}


def request(url, method, path, body=b"", headers=None, raw_length=None):
    """Send one HTTP request by hand (so that any header can be wrong); (status, body)."""
    host, port = url.split("//")[1].split(":")
    head = {"Host": f"127.0.0.1:{port}", **(headers or {})}
    if method == "POST":
        head.setdefault("Content-Length", str(len(body)) if raw_length is None else raw_length)
    lines = [f"{method} {path} HTTP/1.1"] + [f"{k}: {v}" for k, v in head.items() if v is not None]
    with socket.create_connection((host, int(port)), timeout=10) as sock:
        sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode() + body)
        sock.shutdown(socket.SHUT_WR)
        data = b""
        while chunk := sock.recv(65536):
            data += chunk
    status = int(data.split(b" ", 2)[1])
    return status, data.split(b"\r\n\r\n", 1)[1]


@pytest.fixture
def saved(annotate_server):
    """The server with a first save made through the door: (address, folder, token, init text)."""
    url, notes, token = annotate_server
    body = json.dumps({"init": joints_doc(), "keys": [joints_doc(1005, 120)],
                       "occluded": ["l_wrist:1002-1004"]}).encode()
    status, _ = request(url, "POST", "/api/annotations", body, {
        "Content-Type": "application/json", "X-Usdsprite-Token": token})
    assert status == 200
    return url, notes, token, (notes / "init.json").read_text()


def files(notes):
    return {p.name: p.read_text() for p in sorted(notes.iterdir())}


def test_the_page_needs_the_launch_token_and_this_host(annotate_server):
    url, _, token = annotate_server
    assert request(url, "GET", f"/?token={token}")[0] == 200
    assert request(url, "GET", "/")[0] == 400  # no token: the printed address has it
    assert request(url, "GET", "/?token=guess")[0] == 400
    assert request(url, "GET", f"/api/info?token={token}")[0] == 200
    assert request(url, "GET", "/api/info")[0] == 400
    assert request(url, "GET", "/api/frame/1003.jpg")[0] == 400
    # DNS rebinding: the right address under another name, token and all
    status, body = request(url, "GET", f"/api/info?token={token}", headers={"Host": "evil.example:80"})
    assert status == 400 and b"footage" not in body
    assert request(url, "GET", f"/api/info?token={token}", headers={"Host": None})[0] == 400


def test_hostile_posts_change_nothing(saved, capfd):
    url, notes, token, _ = saved
    before = files(notes)
    evil = json.dumps({"init": joints_doc(1001, 5), "keys": [], "occluded": []}).encode()
    attempts = [
        # a cross-origin form post: text/plain, no preflight, no token
        ({"Content-Type": "text/plain", "Origin": "http://evil.example"}, 400),
        # with the token but from another page
        ({"Content-Type": "application/json", "Origin": "http://evil.example",
          "X-Usdsprite-Token": token}, 400),
        # the token, this page, but not JSON
        ({"Content-Type": "text/plain", "X-Usdsprite-Token": token,
          "Origin": f"http://127.0.0.1:{url.rsplit(':', 1)[1]}"}, 400),
        ({"Content-Type": "application/json", "X-Usdsprite-Token": "wrong"}, 400),
    ]
    capfd.readouterr()
    for headers, want in attempts:
        assert request(url, "POST", "/api/annotations", evil, headers)[0] == want, headers
    assert files(notes) == before
    err = capfd.readouterr().err
    assert err.count("annotate: refused POST /api/annotations") == len(attempts), err
    assert "Traceback" not in err


BAD_BODIES = {
    "a JSON array": b"[1, 2]",
    "not JSON": b"{init: 1}",
    "1e400": json.dumps({"init": joints_doc()}).replace("100.0", "1e400", 1).encode(),
    "NaN": json.dumps({"init": joints_doc()}).replace("100.0", "NaN", 1).encode(),
    "100k-deep nesting": b"[" * 100_000 + b"]" * 100_000,
    "a frame outside the footage": json.dumps({"init": joints_doc(5000)}).encode(),
    "a joint missing": json.dumps({"init": {"frame": 1001, "joints": {"head": [1, 2]}}}).encode(),
    "a joint far outside the image": json.dumps({"init": joints_doc(1001, 1e7)}).encode(),
    "an occlusion that does not parse": json.dumps({"occluded": ["wrist from 3 to 5"]}).encode(),
    "an unknown field": json.dumps({"init": joints_doc(), "delete": ["init.json"]}).encode(),
    "keys not a list": json.dumps({"keys": "key_1001.json"}).encode(),
    "not UTF-8": b'{"init": "\xff"}',
}


@pytest.mark.parametrize("what", BAD_BODIES)
def test_malformed_saves_are_400_with_one_line(saved, capfd, what):
    url, notes, token, _ = saved
    before = files(notes)
    capfd.readouterr()
    status, body = request(url, "POST", "/api/annotations", BAD_BODIES[what], {
        "Content-Type": "application/json", "X-Usdsprite-Token": token})
    assert status == 400, body
    assert "error" in json.loads(body)
    assert files(notes) == before
    err = capfd.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err


@pytest.mark.parametrize("length", ["abc", "-5", "225000000", ""])
def test_bad_lengths_are_refused_before_reading(saved, length):
    url, notes, token, _ = saved
    before = files(notes)
    status, body = request(url, "POST", "/api/annotations", b"{}", {
        "Content-Type": "application/json", "X-Usdsprite-Token": token}, raw_length=length)
    assert status == 400, body
    assert files(notes) == before


def test_aborted_connections_print_no_tracebacks(annotate_server, capfd):
    url, _, _ = annotate_server
    host, port = url.split("//")[1].split(":")
    capfd.readouterr()
    for i in range(60):
        with socket.create_connection((host, int(port)), timeout=5) as sock:
            sock.sendall(b"POST /api/annotations HTTP/1.1\r\nContent-Length: 900\r\n"[: 10 + i % 40])
    # the server still answers afterwards
    assert request(url, "GET", "/app.js")[0] == 200
    assert "Traceback" not in capfd.readouterr().err


def test_a_good_save_still_works_and_propose_checks_its_frame(saved):
    url, notes, token, init = saved
    assert json.loads(init)["frame"] == 1001
    assert (notes / "key_1005.json").exists() and (notes / "occluded.txt").read_text() == "l_wrist:1002-1004\n"
    status, body = request(url, "POST", "/api/propose", b'{"frame": "1001"}', {
        "Content-Type": "application/json", "X-Usdsprite-Token": token})
    assert status == 400 and b"frame" in body
