"""Task understanding: a natural-language command -> (object, action, mode) (paper §III-A).

Reads   the command text; ``parser.*`` (conf/parser/rules.yaml or llm.yaml), whose ``vocabulary``
        node (conf/parser/vocabulary/default.yaml) lists the allowed objects, actions and modes
        and the phrases naming them.
Returns {"object": paper_cup|plastic_cup|glass_goblet, "action": pick_up|pick_and_place|hand_over,
         "mode": gently|default|firmly}; stages/task.py turns it into the task tuple.

Two parsers, one contract:
- ``rules`` (default): deterministic and offline. Phrase matching on normalised words, longest
  phrase first, ``*`` gaps for split verbs ("pick the cup up"); the most specific action wins
  (``action_priority``); an unknown object, two different objects, or a gentle and a firm adverb
  together is a UserError naming what was not understood.
- ``llm``: any OpenAI-compatible chat endpoint (Ollama, vLLM, llama.cpp's server), stdlib
  ``urllib`` only, asked for a JSON object and validated against the same vocabulary.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass

from .errors import UserError, check_positive

GAP = "*"
#: How much of an unusable server answer an error message quotes.
ANSWER_SNIPPET_CHARS = 80


def parse_command(text: str, parser_cfg) -> dict:
    """The command's {object, action, mode}, by the parser ``parser_cfg.name`` (rules | llm)."""
    name = str(parser_cfg.get("name"))
    if not str(text or "").strip():
        raise UserError(f"command={str(text or '')!r}: expected a command such as "
                        "\"gently hand over the wine glass\" (or no command= at all)")
    if name == "rules":
        return parse_rules(str(text), parser_cfg.vocabulary)
    if name == "llm":
        return parse_llm(str(text), parser_cfg)
    raise UserError(f"parser={name}: unknown parser (expected rules or llm)")


# ------------------------------------------------------------------------------------------------
# Rules parser
# ------------------------------------------------------------------------------------------------

def words(text: str) -> list[str]:
    """Lower-case word stems: apostrophes dropped ("don't" -> dont), other punctuation splits."""
    return [stem(w) for w in re.findall(r"[a-z0-9]+", _plain(text))]


def clause_numbers(text: str, clause_words) -> list[int]:
    """The clause of each of ``words(text)``: a clause ends at , ; : . ! ? or a dash, and
    before each of ``clause_words`` (stemmed like the command)."""
    breaks = {stem(w) for w in clause_words}
    numbers, clause = [], 0
    for token in re.finditer(r"[a-z0-9]+|[,;:.!?\u2013\u2014]|(?<!\w)-+(?!\w)", _plain(text)):
        word = token.group()
        if not word[0].isalnum() or stem(word) in breaks:
            clause += 1
        if word[0].isalnum():
            numbers.append(clause)
    return numbers


def _plain(text: str) -> str:
    return re.sub(r"['\u2019]", "", text.lower())


def stem(word: str) -> str:
    """A crude English stem, applied alike to the command and the vocabulary, so inflections
    match: giving/gives/give -> giv, putting -> put, glasses -> glass, placed -> plac."""
    for suffix in ("ing", "ed", "es", "s"):
        if word.endswith(suffix) and not word.endswith("ss") and len(word) - len(suffix) >= 3:
            word = word[: -len(suffix)]
            break
    if len(word) > 3 and word[-1] == word[-2] and word[-1] not in "aeioulsf":
        word = word[:-1]                                              # putt -> put, sett -> set
    if len(word) > 3 and word.endswith("e"):
        word = word[:-1]                                              # give -> giv
    return word


@dataclass(frozen=True)
class Match:
    """One vocabulary phrase found in the command."""

    label: str                 # the object, action or mode it names
    phrase: str
    positions: tuple[int, ...]  # indices of the command words it uses

    @property
    def span(self) -> int:
        return self.positions[-1] - self.positions[0] + 1


def find_phrase(tokens: list[str], phrase: str, max_gap: int) -> list[tuple[int, ...]]:
    """Every occurrence of ``phrase`` in ``tokens`` (``*`` = up to ``max_gap`` other words).

    Returns a list of word-index tuples, one per occurrence, for the phrase's words.
    """
    parts = phrase.split()
    found = []
    for start in range(len(tokens)):
        positions, at, gap = [], start, 0
        for part in parts:
            if part == GAP:
                gap = max_gap
                continue
            window = range(at, min(at + gap + 1, len(tokens)))
            hit = next((i for i in window if tokens[i] == part), None)
            if hit is None:
                break
            positions.append(hit)
            at, gap = hit + 1, 0
        else:
            if positions and positions[0] == start:
                found.append(tuple(positions))
    return found


def phrase_matches(tokens: list[str], table: dict, max_gap: int) -> list[Match]:
    """All matches of a {label: [phrases]} table, longest phrase first; words used once only."""
    candidates = []
    for label, phrases in table.items():
        for phrase in phrases:
            normal = " ".join(GAP if p == GAP else " ".join(words(p)) for p in str(phrase).split())
            for positions in find_phrase(tokens, normal, max_gap):
                candidates.append(Match(str(label), str(phrase), positions))
    candidates.sort(key=lambda m: (-len(m.positions), -m.span, m.positions[0]))
    used: set[int] = set()
    accepted = []
    for match in candidates:
        if used.isdisjoint(match.positions):
            accepted.append(match)
            used.update(match.positions)
    return sorted(accepted, key=lambda m: m.positions[0])


def parse_rules(text: str, vocab) -> dict:
    """Deterministic phrase matching of ``text`` on the vocabulary (see module docstring)."""
    tokens = words(text)
    gap = int(vocab.max_gap_words)
    return {"object": resolve_object(text, tokens, vocab, gap),
            "action": resolve_action(tokens, vocab, gap),
            "mode": resolve_mode(text, tokens, clause_numbers(text, vocab.clause_words), vocab, gap)}


def known_objects(vocab) -> str:
    """"paper_cup ('paper cup', 'coffee cup'), ...": the objects and two phrases for each."""
    def examples(phrases):
        return ", ".join(repr(str(p)) for p in [p for p in phrases if GAP not in str(p)][:2])

    return ", ".join(f"{name} ({examples(phrases)})" for name, phrases in vocab.objects.items())


def resolve_object(text: str, tokens: list[str], vocab, gap: int) -> str:
    table = {**{k: list(v) for k, v in vocab.objects.items()},
             **{f"?{k}": [k] for k in vocab.get("ambiguous", {})}}
    matches = phrase_matches(tokens, table, gap)
    named = {m.label for m in matches if not m.label.startswith("?")}
    if len(named) > 1:
        found = ", ".join(f'"{m.phrase}" ({m.label})' for m in matches
                          if not m.label.startswith("?"))
        raise UserError(f'command="{text}": names two different objects: {found} '
                        f"(expected one of: {known_objects(vocab)})")
    if named:
        return named.pop()
    vague = [m for m in matches if m.label.startswith("?")]
    if vague:
        word = vague[0].label[1:]
        options = ", ".join(vocab.ambiguous[word])
        raise UserError(f'command="{text}": "{word}" could be {options}; say which '
                        f"(known objects: {known_objects(vocab)})")
    raise UserError(f'command="{text}": no known object understood '
                    f"(known objects: {known_objects(vocab)})")


def resolve_action(tokens: list[str], vocab, gap: int) -> str:
    named = {m.label for m in phrase_matches(tokens, vocab.actions, gap)}
    for action in vocab.action_priority:
        if action in named:
            return str(action)
    return str(vocab.default_action)


def resolve_mode(text: str, tokens: list[str], clauses: list[int], vocab, gap: int) -> str:
    """The mode the command asks for; a phrase after a negation in its clause does not count."""
    negations = {stem(w) for w in vocab.negations}

    def negated(m: Match) -> bool:
        first = m.positions[0]
        return any(tokens[i] in negations for i in range(first) if clauses[i] == clauses[first])

    matches = [m for m in phrase_matches(tokens, vocab.modes, gap) if not negated(m)]
    named = {m.label for m in matches}
    if len(named) > 1:
        found = ", ".join(f'"{m.phrase}" ({m.label})' for m in matches)
        raise UserError(f'command="{text}": asks for contradictory modes: {found} '
                        f"(expected at most one of: {', '.join(vocab.modes)})")
    return named.pop() if named else str(vocab.default_mode)


# ------------------------------------------------------------------------------------------------
# LLM parser (OpenAI-compatible chat completions)
# ------------------------------------------------------------------------------------------------

def allowed_values(vocab) -> dict[str, list[str]]:
    """The values each field of the answer may take."""
    modes = [str(m) for m in vocab.modes]
    if str(vocab.default_mode) not in modes:
        modes.insert(len(modes) // 2, str(vocab.default_mode))
    return {"object": [str(o) for o in vocab.objects], "action": [str(a) for a in vocab.actions],
            "mode": modes}


def chat_request(text: str, cfg) -> dict:
    """The JSON body of the chat-completions request: system prompt, the command, JSON mode."""
    allowed = allowed_values(cfg.vocabulary)
    system = str(cfg.system_prompt).format(
        **{f"{field}s": ", ".join(f'"{v}"' for v in values) for field, values in allowed.items()})
    return {"model": str(cfg.model), "temperature": float(cfg.temperature),
            "response_format": {"type": "json_object"},
            "messages": [{"role": "system", "content": system}, {"role": "user", "content": text}]}


def parse_llm(text: str, cfg) -> dict:
    """POST the command to ``{parser.base_url}/chat/completions`` and validate the JSON answer."""
    import urllib.error
    import urllib.request

    base = "" if cfg.get("base_url") is None else str(cfg.base_url).strip()
    if not base.startswith(("http://", "https://")):
        raise UserError(f"parser.base_url={cfg.get('base_url')}: expected an http(s):// URL of an "
                        "OpenAI-compatible server (or parser=rules)")
    timeout_s = check_positive("parser.timeout_s", cfg.timeout_s, "seconds")
    url = base.rstrip("/") + "/chat/completions"
    headers = {"Content-Type": "application/json"}
    if cfg.get("api_key"):
        headers["Authorization"] = f"Bearer {cfg.api_key}"
    request = urllib.request.Request(url, data=json.dumps(chat_request(text, cfg)).encode(),
                                     headers=headers, method="POST")
    try:
        with urllib.request.urlopen(request, timeout=timeout_s) as response:
            body = response.read().decode("utf-8", errors="replace")
    except urllib.error.HTTPError as exc:
        raise UserError(f"parser.base_url={cfg.base_url}: the chat endpoint answered HTTP "
                        f"{exc.code} {exc.reason} (expected an OpenAI-compatible server "
                        f"serving model {cfg.model})") from exc
    except (urllib.error.URLError, OSError) as exc:  # refused, unknown host, timeout
        reason = getattr(exc, "reason", exc)
        raise UserError(f"parser.base_url={cfg.base_url}: chat endpoint unreachable ({reason}); "
                        "start the server or use parser=rules") from exc
    return validate_answer(text, answer_content(body, cfg), cfg.vocabulary)


def answer_content(body: str, cfg) -> str:
    """The assistant message's text from a chat-completions response body."""
    try:
        return str(json.loads(body)["choices"][0]["message"]["content"])
    except (ValueError, KeyError, IndexError, TypeError) as exc:
        raise UserError(f"parser.base_url={cfg.base_url}: not a chat-completions response "
                        f"({body[:ANSWER_SNIPPET_CHARS]!r})") from exc


def validate_answer(text: str, content: str, vocab) -> dict:
    """The model's JSON answer checked against the allowed values, or a UserError saying why."""
    block = re.search(r"\{.*\}", content, flags=re.DOTALL)  # tolerate ```json fences
    try:
        answer = json.loads(block.group(0) if block else content)
    except ValueError:
        answer = None
    if not isinstance(answer, dict):
        raise UserError(f'parser=llm: the model\'s answer to command="{text}" is not a JSON '
                        f"object ({content[:ANSWER_SNIPPET_CHARS]!r})")
    if answer.get("error"):
        raise UserError(f'command="{text}": {answer["error"]} '
                        f"(known objects: {known_objects(vocab)})")
    allowed = allowed_values(vocab)
    result = {}
    for field, values in allowed.items():
        value = answer.get(field)
        if value not in values:
            known = f" (known objects: {known_objects(vocab)})" if field == "object" else ""
            raise UserError(f'parser=llm: the model read {field}={value!r} from command="{text}" '
                            f"(expected one of: {', '.join(values)}){known}")
        result[field] = str(value)
    return result
