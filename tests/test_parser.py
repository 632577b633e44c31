"""The command parsers: the rules parser on a table of phrasings, garbage and contradictions; the
LLM parser against a small OpenAI-compatible HTTP server started by the test on 127.0.0.1."""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, HTTPServer

import pytest
from omegaconf import OmegaConf

from stages.command_parser import parse_command
from stages.errors import UserError


@pytest.fixture(scope="module")
def rules(request):
    from conftest import compose_config

    return compose_config(["parser=rules"]).parser


@pytest.fixture(scope="module")
def llm_base():
    from conftest import compose_config

    return compose_config(["parser=llm"]).parser


PHRASINGS = [
    ("gently hand over the wine glass", "glass_goblet", "hand_over", "gently"),
    ("Pick up the paper cup.", "paper_cup", "pick_up", "default"),
    ("Could you please pick the plastic cup up?", "plastic_cup", "pick_up", "default"),
    ("pick it up and hand it to me -- the goblet, please", "glass_goblet", "hand_over", "default"),
    ("Please put the coffee cup on the tray", "paper_cup", "pick_and_place", "default"),
    ("place the disposable cup over there, carefully", "plastic_cup", "pick_and_place", "gently"),
    ("Move the stemmed glass to the left side of the table", "glass_goblet", "pick_and_place",
     "default"),
    ("FIRMLY GRAB THE GLASS GOBLET!!!", "glass_goblet", "pick_up", "firmly"),
    ("would you mind giving me the paper cup", "paper_cup", "hand_over", "default"),
    ("give me the wine glass", "glass_goblet", "hand_over", "default"),
    ("the wine glass, gently", "glass_goblet", "pick_up", "gently"),
    ("softly lift the plastic cup", "plastic_cup", "pick_up", "gently"),
    ("hold the coffee cup tightly", "paper_cup", "pick_up", "firmly"),
    ("Bring the goblet to me, securely.", "glass_goblet", "hand_over", "firmly"),
    ("bring the paper cup to the sink", "paper_cup", "pick_and_place", "default"),
    ("take the plastic coffee cup to the bin", "plastic_cup", "pick_and_place", "default"),
    ("Pass me that wine-glass, delicately", "glass_goblet", "hand_over", "gently"),
    ("can you grasp the disposable cup firmly and set it down on the shelf", "plastic_cup",
     "pick_and_place", "firmly"),
    ("lift the glass carefully and hand it over", "glass_goblet", "hand_over", "gently"),
    ("I'd like you to pick up the paper cup with care", "paper_cup", "pick_up", "gently"),
    ("wine glass: pick up", "glass_goblet", "pick_up", "default"),
    ("kindly fetch the goblet for me", "glass_goblet", "hand_over", "default"),
    ("grab the red plastic cup and put it in the box", "plastic_cup", "pick_and_place", "default"),
    ("  pick   up\tthe   PAPER   cup  ", "paper_cup", "pick_up", "default"),
    ("don't squeeze it - lift the plastic cup, not too tightly", "plastic_cup", "pick_up",
     "default"),
    ("Hand the champagne glass over, firmly please.", "glass_goblet", "hand_over", "firmly"),
    # a negation reaches to the end of its clause, not a fixed number of words
    ("don't squeeze the paper cup too tightly", "paper_cup", "pick_up", "default"),
    ("don't spill it and hold the goblet firmly", "glass_goblet", "pick_up", "firmly"),
    ("never drop the plastic cup; grip it securely", "plastic_cup", "pick_up", "firmly"),
    ("relocate the takeaway cup to the counter gently", "paper_cup", "pick_and_place", "gently"),
    ("Gently, gently: the goblet, pick it up", "glass_goblet", "pick_up", "gently"),
    ("glass goblet made of glass, lift it", "glass_goblet", "pick_up", "default"),
]


@pytest.mark.parametrize("text, obj, action, mode", PHRASINGS)
def test_rules_parser_reads_phrasings(rules, text, obj, action, mode):
    assert parse_command(text, rules) == {"object": obj, "action": action, "mode": mode}


def test_the_table_covers_every_value():
    assert {p[1] for p in PHRASINGS} == {"paper_cup", "plastic_cup", "glass_goblet"}
    assert {p[2] for p in PHRASINGS} == {"pick_up", "pick_and_place", "hand_over"}
    assert {p[3] for p in PHRASINGS} == {"gently", "default", "firmly"}


@pytest.mark.parametrize("text, fragment", [
    ("pick up the banana", "no known object"),
    ("asdf qwer zxcv", "no known object"),
    ("!!!???", "no known object"),
    ("grab the cup", '"cup" could be paper_cup, plastic_cup'),
    ("take the wine glass and the paper cup", "two different objects"),
    ("put the plastic cup next to the coffee cup", "two different objects"),
    ("gently but firmly lift the glass", "contradictory modes"),
    ("carefully hold the paper cup tightly", "contradictory modes"),
])
def test_rules_parser_rejects_garbage_and_contradictions(rules, text, fragment):
    with pytest.raises(UserError) as err:
        parse_command(text, rules)
    message = str(err.value)
    assert fragment in message and "\n" not in message
    assert f'command="{text}"' in message
    if "object" in fragment:
        for known in ("paper_cup", "plastic_cup", "glass_goblet"):
            assert known in message


def test_an_empty_command_is_a_user_error(rules):
    with pytest.raises(UserError, match="command"):
        parse_command("   ", rules)


def test_an_unknown_parser_is_a_user_error(rules):
    bad = OmegaConf.merge(rules, {"name": "magic"})
    with pytest.raises(UserError, match="parser=magic"):
        parse_command("pick up the goblet", bad)


def test_the_vocabulary_is_read_from_conf(rules):
    """A synonym added in the config is understood: nothing is hard-coded in the parser."""
    extended = OmegaConf.merge(rules, {"vocabulary": {"objects": {"paper_cup": ["beaker"]}}})
    assert parse_command("lift the beaker", extended)["object"] == "paper_cup"
    with pytest.raises(UserError):
        parse_command("lift the beaker", rules)


# ------------------------------------------------------------------------------------------------
# LLM parser against a local OpenAI-compatible server
# ------------------------------------------------------------------------------------------------

class FakeChatServer:
    """An OpenAI-compatible /v1/chat/completions on 127.0.0.1 (port 0), answering ``content``."""

    def __init__(self):
        self.content = "{}"
        self.requests: list[dict] = []
        self.headers: list[dict] = []
        server = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self):  # noqa: N802 (http.server API)
                length = int(self.headers.get("Content-Length", 0))
                server.requests.append(json.loads(self.rfile.read(length)))
                server.headers.append(dict(self.headers))
                if self.path != "/v1/chat/completions":
                    self.send_error(404)
                    return
                body = json.dumps({"choices": [{"index": 0, "message": {
                    "role": "assistant", "content": server.content}}]}).encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *args):
                pass

        self.httpd = HTTPServer(("127.0.0.1", 0), Handler)
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()
        self.base_url = f"http://127.0.0.1:{self.httpd.server_port}/v1"

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def server():
    fake = FakeChatServer()
    yield fake
    fake.close()


def llm_config(base, base_url, **extra):
    return OmegaConf.merge(base, {"base_url": base_url, "timeout_s": 5.0, **extra})


def test_llm_parser_returns_a_valid_answer(llm_base, server):
    server.content = json.dumps({"object": "glass_goblet", "action": "hand_over", "mode": "gently"})
    cfg = llm_config(llm_base, server.base_url, api_key="secret")
    text = "gently hand over the wine glass"
    assert parse_command(text, cfg) == {"object": "glass_goblet", "action": "hand_over",
                                        "mode": "gently"}
    (request,) = server.requests
    assert request["model"] == cfg.model
    assert request["response_format"] == {"type": "json_object"}
    assert request["messages"][-1] == {"role": "user", "content": text}
    system = request["messages"][0]["content"]
    for value in ("paper_cup", "plastic_cup", "glass_goblet", "pick_up", "pick_and_place",
                  "hand_over", "gently", "default", "firmly"):
        assert f'"{value}"' in system
    assert server.headers[0]["Authorization"] == "Bearer secret"


def test_llm_parser_accepts_a_fenced_json_answer(llm_base, server):
    server.content = '```json\n{"object": "paper_cup", "action": "pick_up", "mode": "default"}\n```'
    assert parse_command("pick up the paper cup", llm_config(llm_base, server.base_url))["object"] \
        == "paper_cup"


@pytest.mark.parametrize("content, fragment", [
    ("this is not json", "not a JSON object"),
    ('["paper_cup"]', "not a JSON object"),
    ('{"object": "banana", "action": "pick_up", "mode": "default"}', "object='banana'"),
    ('{"object": "paper_cup", "action": "juggle", "mode": "default"}', "action='juggle'"),
    ('{"object": "paper_cup", "action": "pick_up", "mode": "violently"}', "mode='violently'"),
    ('{"object": "paper_cup", "action": "pick_up"}', "mode=None"),
    ('{"error": "two different objects"}', "two different objects"),
])
def test_llm_parser_rejects_invalid_answers(llm_base, server, content, fragment):
    server.content = content
    with pytest.raises(UserError) as err:
        parse_command("pick up the thing", llm_config(llm_base, server.base_url))
    assert fragment in str(err.value) and "\n" not in str(err.value)


def test_llm_parser_reports_a_wrong_endpoint(llm_base, server):
    with pytest.raises(UserError, match="HTTP 404"):
        parse_command("pick up the goblet", llm_config(llm_base, server.base_url + "/oops"))


def test_llm_parser_reports_an_unreachable_server(llm_base):
    down = FakeChatServer()
    url = down.base_url
    down.close()                                                   # nothing listens there now
    with pytest.raises(UserError, match=r"parser.base_url=.*unreachable.*parser=rules"):
        parse_command("pick up the goblet", llm_config(llm_base, url))


@pytest.mark.parametrize("extra, named", [({"base_url": None}, "parser.base_url=None: expected an http(s):// URL"),
                                          ({"base_url": "localhost:8000"}, "parser.base_url=localhost:8000: expected"),
                                          ({"timeout_s": "abc"}, "parser.timeout_s=abc: expected a positive number")])
def test_llm_parser_refuses_a_bad_endpoint_setting_before_any_request(llm_base, extra, named):
    cfg = OmegaConf.merge(llm_config(llm_base, "http://127.0.0.1:9"), extra)
    with pytest.raises(UserError) as err:
        parse_command("pick up the goblet", cfg)
    assert str(err.value).startswith(named) and "\n" not in str(err.value)
