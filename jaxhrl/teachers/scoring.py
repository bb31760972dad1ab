"""`ScoringBackend`: the embedded model answers by ranking the candidate goals by their
log-likelihood instead of sampling an answer under a grammar.

One label is one prompt evaluation plus one batch for all candidates:

* The prompt (chat template, then ``{"goal": "``) is evaluated in one of ``slots`` KV
  sequences that keep recent prompts. It starts from the slot sharing the longest token prefix
  with it (the system message at least; with the areas text, whose lines change least often
  first, usually most of a state of the same episode), so only the new suffix is evaluated.
* The candidates' tokens form a trie. Every inner node is one token of one batch, at position
  prompt length + depth, tagged with the KV sequences of all candidates below it (one sequence
  per candidate, each also tagged on the prompt's cells, which the unified KV cache shares
  without copying). The attention mask then lets each node see exactly its own path. A leaf
  token needs no evaluation: its log-probability is read from its parent's logits.
* A candidate's score is the sum of its tokens' log-probabilities (the probability of the whole
  goal text); the best one is returned as the canonical JSON answer. The candidates' sequences
  are dropped afterwards; the prompt stays in its slot for later calls.

Sampling under the grammar (`backends.EmbeddedBackend`) evaluates the same prompt but then
decodes about 16 tokens one at a time with a grammar check per token; scoring replaces those
sequential steps by one batch of about 20-40 tokens.
"""

from __future__ import annotations

import ctypes
import os
import threading
import time

import numpy as np

from jaxhrl.env import grammar
from jaxhrl.teachers import answers, prompt
from jaxhrl.teachers.transport import Completion, smollm2_path

ANSWER_PREFIX = '{"goal": "'


class _Node:
    __slots__ = ("token", "depth", "children", "leaves", "row")

    def __init__(self, token: int, depth: int):
        self.token, self.depth, self.children, self.leaves, self.row = token, depth, {}, [], -1


class ScoringBackend:
    """llama.cpp in this process (low-level API), answering by candidate scoring.

    ``complete(system, user, timeout, choices)`` scores ``choices`` (choice indices; all 48 when
    None). One model, one context, one lock: a llama.cpp context is not thread-safe."""

    scores_choices = True  # the label cache passes each state's candidates

    def __init__(self, model_path: str | None = None, n_threads: int = 1, n_ctx: int = 2048, n_batch: int = 512,
                 slots: int = 4, max_tokens: int | None = None):  # max_tokens: nothing is generated
        import llama_cpp
        from llama_cpp._logger import set_verbose
        from llama_cpp.llama_chat_format import Jinja2ChatFormatter

        set_verbose(False)  # llama.cpp's loading chatter: errors only
        self._L = L = llama_cpp
        self.model_path = model_path or smollm2_path()
        self.name = f"embedded:{os.path.basename(self.model_path)}"
        self.identity = f"{self.name}|score"
        L.llama_backend_init()
        mparams = L.llama_model_default_params()
        self._model = L.llama_model_load_from_file(self.model_path.encode(), mparams)
        if not self._model:
            raise RuntimeError(f"llama.cpp could not load {self.model_path}")
        self._vocab = L.llama_model_get_vocab(self._model)
        self.n_vocab = L.llama_vocab_n_tokens(self._vocab)
        cparams = L.llama_context_default_params()
        # llama.cpp computes batches of more than 32 tokens on another kernel path whose
        # rounding differs (up to 0.4 in a goal's log-likelihood, measured): with every step at
        # most 32 tokens, a label does not depend on which prefix happened to be cached.
        cparams.n_ctx, cparams.n_batch, cparams.n_ubatch = n_ctx, n_batch, 32
        cparams.n_seq_max = slots + grammar.NUM_CHOICES  # the prompt slots, then one per candidate
        cparams.kv_unified = True  # candidates share the prompt's cells instead of copies
        cparams.n_threads = cparams.n_threads_batch = n_threads
        self._ctx = L.llama_init_from_model(self._model, cparams)
        if not self._ctx:
            raise RuntimeError("llama.cpp could not create a context")
        self._mem = L.llama_get_memory(self._ctx)
        self.n_ctx, self.n_batch = n_ctx, n_batch
        self._batch = L.llama_batch_init(n_batch, 0, grammar.NUM_CHOICES)
        template = L.llama_model_chat_template(self._model, None)
        if not template:
            raise RuntimeError(f"{self.model_path} has no chat template")
        self._format = Jinja2ChatFormatter(template.decode(), eos_token=self._piece(L.llama_vocab_eos(self._vocab)),
                                           bos_token=self._piece(L.llama_vocab_bos(self._vocab)))
        # Each goal's tokens after the answer prefix, tokenised on their own: the path the model
        # would take after '{"goal": "' ends a token (the prompt is tokenised up to that point).
        self._goal_tokens = [self.tokenize(c.text, special=False) for c in grammar.CHOICES]
        # A few slots: enough for the states of the same episode that arrive close together;
        # every cell a slot keeps is attended to by later tokens, so more slots cost time.
        self._slots: list[list[int]] = [[] for _ in range(slots)]  # the tokens each prompt slot holds
        self._used = list(range(slots))  # slot ids, least recently used first
        self._lock = threading.Lock()

    # ------------------------------------------------------------- llama.cpp helpers

    def _piece(self, token: int) -> str:
        buf = ctypes.create_string_buffer(64)
        n = self._L.llama_token_to_piece(self._vocab, token, buf, len(buf), 0, True)
        return buf.raw[:max(0, n)].decode(errors="ignore")

    def tokenize(self, text: str, special: bool = True) -> list[int]:
        data = text.encode()
        out = (self._L.llama_token * (len(data) + 8))()
        n = self._L.llama_tokenize(self._vocab, data, len(data), out, len(out), False, special)
        if n < 0:
            raise RuntimeError("tokenisation overflow")
        return list(out[:n])

    def _add(self, i: int, token: int, pos: int, seqs, logits: bool) -> None:
        b = self._batch
        b.token[i], b.pos[i], b.n_seq_id[i], b.logits[i] = token, pos, len(seqs), logits
        for k, s in enumerate(seqs):
            b.seq_id[i][k] = s

    def _decode(self, n: int) -> None:
        self._batch.n_tokens = n
        rc = self._L.llama_decode(self._ctx, self._batch)
        if rc != 0:
            raise RuntimeError(f"llama_decode failed ({rc})")

    def _logits(self, row: int) -> np.ndarray:
        ptr = self._L.llama_get_logits_ith(self._ctx, row)
        logits = np.ctypeslib.as_array(ptr, shape=(self.n_vocab,)).astype(np.float64)
        logits -= logits.max()
        return logits - np.log(np.exp(logits).sum())  # log-softmax

    # ------------------------------------------------------------- one label

    def prompt_tokens(self, system: str, user: str) -> list[int]:
        text = self._format(messages=[{"role": "system", "content": system},
                                      {"role": "user", "content": user}]).prompt
        return self.tokenize(text + ANSWER_PREFIX)

    @staticmethod
    def _common(a: list[int], b: list[int]) -> int:
        n = 0
        for x, y in zip(a, b):
            if x != y:
                break
            n += 1
        return n

    def _eval_prompt(self, tokens: list[int]) -> tuple[int, np.ndarray, int]:
        """Evaluate ``tokens`` in a prompt slot, from the slot with the longest common prefix;
        (slot, log-probabilities of the next token, tokens evaluated)."""
        if len(tokens) + 256 > self.n_ctx:  # room for the candidates' batch too
            raise RuntimeError(f"prompt of {len(tokens)} tokens is too long for the context ({self.n_ctx})")
        try:
            return self._eval_in_slot(tokens)
        except RuntimeError:  # the cache is full of other slots' prompts: start from an empty one
            self._L.llama_memory_clear(self._mem, True)
            self._slots = [[] for _ in self._slots]
            return self._eval_in_slot(tokens)

    def _eval_in_slot(self, tokens: list[int]) -> tuple[int, np.ndarray, int]:
        # The last token is always evaluated: its logits are the answer's first distribution.
        best = max(self._used, key=lambda s: self._common(self._slots[s], tokens[:-1]))
        keep = self._common(self._slots[best], tokens[:-1])
        slot = best if keep == len(self._slots[best]) else self._used[0]  # extend in place, else reuse the oldest
        if slot != best:
            self._L.llama_memory_seq_rm(self._mem, slot, -1, -1)
            self._L.llama_memory_seq_cp(self._mem, best, slot, 0, keep)  # shared cells, no copy
        else:
            self._L.llama_memory_seq_rm(self._mem, slot, keep, -1)
        self._slots[slot] = tokens[:keep]
        self._used.remove(slot)
        self._used.append(slot)
        for start in range(keep, len(tokens), self.n_batch):
            chunk = tokens[start:start + self.n_batch]
            for i, t in enumerate(chunk):
                self._add(i, t, start + i, (slot,), i == len(chunk) - 1)
            try:
                self._decode(len(chunk))
            except RuntimeError:
                self._slots[slot] = []  # cells of a failed batch are not trusted
                self._L.llama_memory_seq_rm(self._mem, slot, -1, -1)
                raise
            self._slots[slot] += chunk
        return slot, self._logits(-1), len(tokens) - keep

    def score(self, system: str, user: str, choices=None) -> tuple[list[int], np.ndarray, int]:
        """(candidates, their log-likelihoods, prompt tokens) for this prompt."""
        choices = list(range(grammar.NUM_CHOICES)) if choices is None else [int(c) for c in choices]
        tokens = self.prompt_tokens(system, user)
        with self._lock:
            slot, first, self.last_evaluated = self._eval_prompt(tokens)
            base = len(self._slots)
            root = _Node(-1, -1)
            for seq, choice in enumerate(choices, start=base):
                node = root
                for depth, t in enumerate(self._goal_tokens[choice]):
                    node = node.children.setdefault(t, _Node(t, depth))
                    node.leaves.append(seq)
            inner, stack = [], list(root.children.values())
            while stack:
                node = stack.pop()
                if node.children:
                    node.row = len(inner)
                    inner.append(node)
                    stack += node.children.values()
            n_prompt = len(tokens)
            self.last_inner = len(inner)
            if len(inner) > self.n_batch:  # llama.cpp aborts the process on an oversized batch
                raise RuntimeError(f"{len(inner)} candidate tokens exceed the batch ({self.n_batch})")
            if inner:
                for seq in range(base, base + len(choices)):
                    self._L.llama_memory_seq_cp(self._mem, slot, seq, -1, -1)
                try:
                    for i, node in enumerate(inner):
                        self._add(i, node.token, n_prompt + node.depth, node.leaves, True)
                    self._decode(len(inner))
                    logp = {node.row: self._logits(node.row) for node in inner}
                finally:
                    for seq in range(base, base + len(choices)):
                        self._L.llama_memory_seq_rm(self._mem, seq, -1, -1)
            scores = np.zeros(len(choices))
            for k, choice in enumerate(choices):
                dist, node = first, root
                for t in self._goal_tokens[choice]:
                    scores[k] += dist[t]
                    node = node.children[t]
                    if node.children:
                        dist = logp[node.row]
        return choices, scores, n_prompt

    def complete(self, system: str, user: str, timeout: float | None = None, choices=None) -> Completion:
        """The best-scoring candidate as the canonical JSON answer. ``timeout`` is not enforced:
        a call is one prompt evaluation and one batch, and always ends."""
        start = time.monotonic()
        cands, scores, n_prompt = self.score(system, user, choices)
        best = cands[int(np.argmax(scores))]
        return Completion(answers.answer_text(best), n_prompt, time.monotonic() - start)

    def close(self) -> None:
        with self._lock:
            if self._ctx:
                self._L.llama_batch_free(self._batch)
                self._L.llama_free(self._ctx)
                self._L.llama_model_free(self._model)
                self._ctx = self._model = None
