"""Who labels planner states: the `Teacher` protocol and the factory (`base`), the BabyAI-bot
oracle (`bot`), the asynchronous LLM label cache with its sqlite store (`cache`), the prompt and
answer parsing (`prompt`), the LLM back-ends (`backends`: embedded llama.cpp sampling under a
grammar, OpenAI-compatible HTTP, human; `scoring`: embedded llama.cpp ranking candidate goals by
log-likelihood) and a local OpenAI-compatible server for tests (`server`). May import `env` only.
"""
