from vla0_data import chat_turns, system_prompt

# Typed from VLA0-FACTS.md (the official code's string), not produced by the code under test.
OFFICIAL_8_7_1000 = (
    "Analyze the input image and predict robot actions for the next 8 timesteps. Each action has 7 "
    "dimensions. Output a single sequence of 56 integers (0-1000 each), representing the 8 timesteps "
    "sequentially. Provide only space separated numbers. Nothing else."
)


def test_system_prompt_is_verbatim_official():
    assert system_prompt(8, 7, 1000) == OFFICIAL_8_7_1000


def test_system_prompt_substitutes_product():
    p = system_prompt(10, 6, 250)
    assert "next 10 timesteps" in p and "6 dimensions" in p and "60 integers (0-250 each)" in p
    assert "space-separated" not in p


def test_chat_turns_layout():
    turns = chat_turns("SYS", "pick the cube", "1 2 3", n_images=2)
    assert [t["role"] for t in turns] == ["system", "user", "assistant"]
    assert turns[0]["content"] == [{"type": "text", "text": "SYS"}]
    assert turns[1]["content"] == [
        {"type": "image"},
        {"type": "image"},
        {"type": "text", "text": "pick the cube"},
    ]
    assert turns[2]["content"] == [{"type": "text", "text": "1 2 3"}]
    assert [t["role"] for t in chat_turns("SYS", "x")] == ["system", "user"]
