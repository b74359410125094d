"""STATUSTEXT longer than one message, chunked as MAVLink 2 defines it (common.xml, STATUSTEXT extensions).

`text` is char[50] without a terminating NUL when full. `id` is 0 for a text that fits in one message
("the only chunk in the sequence"); a longer text gets one non-zero id shared by all its chunks, and
`chunk_seq` counts them from 0. "Any null character in the text field is taken to mean this was the
last chunk": a chunk shorter than 50 characters ends the text, so a text whose length is a whole
multiple of 50 gets one more, empty, chunk to end it.
"""

from __future__ import annotations

TEXT_LEN = 50
MAX_CHUNKS = 8          # longer texts are cut at MAX_CHUNKS * TEXT_LEN - 1 characters


def encode_text(text: str) -> bytes:
    """The bytes a STATUSTEXT carries: ASCII, anything else replaced by '?', control characters by ' '."""
    return bytes(b if 32 <= b < 127 else 32 for b in text.encode("ascii", "replace"))


def statustext_chunks(text: str) -> list[tuple[bytes, int]]:
    """[(chunk bytes, chunk_seq), ...] for one text; a single entry means id 0."""
    data = encode_text(text)[: MAX_CHUNKS * TEXT_LEN - 1]
    if len(data) <= TEXT_LEN:
        return [(data, 0)]
    chunks = [data[i:i + TEXT_LEN] for i in range(0, len(data), TEXT_LEN)]
    if len(chunks[-1]) == TEXT_LEN:
        chunks.append(b"")
    return [(c, seq) for seq, c in enumerate(chunks)]


def next_chunk_id(previous: int) -> int:
    """The id after `previous` for a chunked text: 1..65535, never 0 (0 means 'not chunked')."""
    return previous % 0xFFFF + 1
