"""errors.clip: values echoed in messages are cut to a bounded length that says what was cut."""

from orientation_planner.errors import clip, ECHO_WIDTH


def test_short_text_is_echoed_whole():
    assert clip('world') == 'world'
    assert clip('x' * ECHO_WIDTH) == 'x' * ECHO_WIDTH


def test_long_text_is_cut_with_an_ellipsis_and_its_length():
    text = 'frame_' + 'x' * 9994
    shown = clip(text)
    assert shown == text[:ECHO_WIDTH] + '... (10000 characters)'
    assert clip(text, 10) == 'frame_xxxx... (10000 characters)'
