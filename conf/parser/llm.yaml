# Parse the command with any OpenAI-compatible chat endpoint (Ollama, vLLM, llama.cpp server).
name: llm
base_url: http://127.0.0.1:11434/v1   # the server's OpenAI-compatible root
model: qwen2.5:7b-instruct
api_key: null                          # sent as a Bearer token when set
timeout_s: 30.0
temperature: 0.0
