"""flexjoint_sim.topic_names: one rule for every bag reader (relative, absolute, namespaced names)."""
import pytest

from flexjoint_sim.topic_names import TopicNameError, absolute_name, match_topics, relative_name

WANT = ["joint_states", "load/joint_states", "effort_command", "/clock"]


@pytest.mark.parametrize("bag, ns", [
    (["joint_states", "load/joint_states", "effort_command", "clock"], "/"),                  # our old bags
    (["/joint_states", "/load/joint_states", "/effort_command", "/clock", "/tf"], "/"),       # ros2 bag record
    (["/r1/joint_states", "/r1/load/joint_states", "/r1/effort_command", "/clock", "/rosout"], "/r1/"),
    (["/a/b/joint_states", "/a/b/load/joint_states", "/a/b/effort_command", "/clock"], "/a/b/"),
])
def test_every_spelling_matches(bag, ns):
    m = match_topics(bag, WANT)
    assert m.namespace == ns and not m.missing
    assert [relative_name(m.topics[w], ns) for w in WANT[:3]] == WANT[:3]
    assert m.topics["/clock"].lstrip("/") == "clock"


def test_a_sub_topic_is_not_a_namespace():
    """/load/joint_states ends in joint_states, but /joint_states is the topic asked for."""
    m = match_topics(["/joint_states", "/load/joint_states"], ["joint_states"])
    assert m.topics["joint_states"] == "/joint_states" and m.extra == ("/load/joint_states",)
    m = match_topics(["/ns/joint_states", "/ns/load/joint_states"], ["joint_states"])
    assert m.namespace == "/ns/" and m.topics["joint_states"] == "/ns/joint_states"


def test_two_namespaces_are_ambiguous_unless_one_is_given():
    bag = ["/left/joint_states", "/right/joint_states"]
    with pytest.raises(TopicNameError, match="several namespaces"):
        match_topics(bag, ["joint_states"])
    assert match_topics(bag, ["joint_states"], namespace="right").topics == {"joint_states": "/right/joint_states"}
    m = match_topics(bag, ["joint_states"], namespace="/elsewhere")
    assert m.missing == ("joint_states",) and not m.topics


def test_absolute_names():
    assert absolute_name("joint_states") == "/joint_states"
    assert absolute_name("joint_states", "/my_robot/") == "/my_robot/joint_states"
    assert absolute_name("/clock", "/my_robot") == "/clock"
    with pytest.raises(TopicNameError):
        absolute_name("/")
