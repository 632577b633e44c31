# Parse the command with any OpenAI-compatible chat endpoint (Ollama, vLLM, llama.cpp server):
# POST {base_url}/chat/completions asking for a JSON object, validated against the vocabulary
# (conf/parser/vocabulary/default.yaml: the allowed objects, actions and modes).
defaults:
  - vocabulary: default
  - _self_

name: llm
base_url: http://127.0.0.1:11434/v1   # the server's OpenAI-compatible root
model: qwen2.5:7b-instruct
api_key: null                          # sent as a Bearer token when set
timeout_s: 30.0                        # seconds to wait for the whole answer
temperature: 0.0                       # deterministic decoding
# {objects}, {actions}, {modes} are filled with the allowed values.
system_prompt: >-
  You extract a robot grasping task from an operator's command. Answer with one JSON object and
  nothing else: {{"object": O, "action": A, "mode": M}} where O is one of {objects}, A is one of
  {actions} and M is one of {modes}. Use "hand_over" when the object is to be given to a person,
  "pick_and_place" when it is to be put somewhere, else "pick_up"; where several apply take the
  first of hand_over, pick_and_place, pick_up. M is "gently" for gentle, careful or soft handling,
  "firmly" for firm, tight or secure handling, else "default". If the command names no object of
  the list, names two different objects, or asks for both gentle and firm handling, answer
  {{"error": "<what was not understood>"}} instead.
