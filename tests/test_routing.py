"""Routing: sender slots, receiver-major links, sender-major flattening, link distances and delivery."""

import numpy as np
import pytest

from wrappers.noise import BitFlip
from wrappers.routing import (
    corrupt,
    corrupt_links,
    deliver,
    flatten_links,
    join_on_links,
    link_distance,
    link_order,
    route,
    sender_index,
    stack_on_links,
    unflatten_links,
    unroute,
)


@pytest.mark.parametrize("num_agents", [1, 2, 3, 5])
def test_sender_index_lists_the_other_agents_in_order(num_agents):
    expected = [[i for i in range(num_agents) if i != j] for j in range(num_agents)]
    index = sender_index(num_agents)
    assert index.shape == (num_agents, num_agents - 1)
    assert index.tolist() == expected
    with pytest.raises(ValueError):
        index[0, 0] = 7


def test_sender_index_rejects_bad_counts():
    with pytest.raises(ValueError, match="got 0"):
        sender_index(0)
    with pytest.raises(TypeError, match=r"2\.5"):
        sender_index(2.5)


@pytest.mark.parametrize("num_agents", [2, 3, 4])
def test_route_puts_each_sender_on_its_slot_over_leading_dims(num_agents):
    rng = np.random.default_rng(1)
    bits = rng.random((4, 3, num_agents, 6)) < 0.5
    links = route(bits)
    assert links.shape == (4, 3, num_agents, num_agents - 1, 6)
    for receiver in range(num_agents):
        senders = [i for i in range(num_agents) if i != receiver]
        for slot, sender in enumerate(senders):
            np.testing.assert_array_equal(links[:, :, receiver, slot], bits[:, :, sender])


def test_route_without_agent_axis_is_refused():
    with pytest.raises(ValueError, match=r"\(5,\)"):
        route(np.zeros(5, dtype=bool))


def test_flatten_links_is_sender_major_and_unflatten_inverts_it():
    rng = np.random.default_rng(2)
    links = rng.random((7, 3, 2, 5)) < 0.5
    flat = flatten_links(links)
    assert flat.shape == (7, 3, 10)
    for slot in range(2):
        np.testing.assert_array_equal(flat[..., slot * 5 : (slot + 1) * 5], links[..., slot, :])
    np.testing.assert_array_equal(unflatten_links(flat, 5), links)
    with pytest.raises(ValueError, match="got 3"):
        unflatten_links(flat, 3)
    with pytest.raises(ValueError, match="at least 3 dimensions"):
        flatten_links(np.zeros((3, 4)))


@pytest.mark.parametrize("metric", ["manhattan", "chebyshev"])
def test_link_distance_matches_pairwise_loop(metric):
    rng = np.random.default_rng(3)
    positions = rng.integers(0, 10, size=(5, 4, 2))
    distance = link_distance(positions, metric=metric)
    assert distance.shape == (5, 4, 3)
    norm = np.sum if metric == "manhattan" else np.max
    for world in range(5):
        for receiver in range(4):
            for slot, sender in enumerate(sender_index(4)[receiver]):
                gap = np.abs(positions[world, receiver] - positions[world, sender])
                assert distance[world, receiver, slot] == norm(gap)


def test_link_distance_rejects_bad_metric_and_shape():
    with pytest.raises(ValueError, match="'euclid'"):
        link_distance(np.zeros((2, 2)), metric="euclid")
    with pytest.raises(ValueError, match=r"\(2, 3\)"):
        link_distance(np.zeros((2, 3)))


def test_deliver_without_noise_gives_each_receiver_the_others_messages():
    rng = np.random.default_rng(4)
    sent = rng.random((16, 3, 8)) < 0.5
    received = deliver(sent)
    assert received.dtype == np.bool_
    assert received.shape == (16, 3, 16)
    np.testing.assert_array_equal(received[:, 0], np.concatenate([sent[:, 1], sent[:, 2]], axis=-1))
    np.testing.assert_array_equal(received[:, 1], np.concatenate([sent[:, 0], sent[:, 2]], axis=-1))
    np.testing.assert_array_equal(received[:, 2], np.concatenate([sent[:, 0], sent[:, 1]], axis=-1))


def test_deliver_applies_noise_then_silences_inactive_senders():
    sent = np.zeros((2, 3, 4), dtype=bool)
    active = np.array([[True, False, True], [True, True, True]])
    received = deliver(sent, BitFlip(1.0), np.random.default_rng(0), sender_active=active)
    expected_world0 = [[0] * 4 + [1] * 4, [1] * 4 + [1] * 4, [1] * 4 + [0] * 4]
    assert received[0].astype(int).tolist() == expected_world0
    assert received[1].all()


def test_deliver_rejects_bad_inputs():
    with pytest.raises(TypeError, match="int64"):
        deliver(np.zeros((1, 2, 3), dtype=np.int64))
    with pytest.raises(TypeError, match="rng must be a numpy Generator"):
        deliver(np.zeros((1, 2, 3), dtype=bool), BitFlip(0.1))
    with pytest.raises(ValueError, match=r"\(1, 2\)"):
        deliver(np.zeros((1, 2, 3), dtype=bool), sender_active=np.ones(3, dtype=bool))


@pytest.mark.parametrize("num_agents", [2, 3, 5])
def test_stacking_separate_messages_on_links_equals_routing_them(num_agents):
    rng = np.random.default_rng(5)
    messages = [(rng.random(6) < 0.5).astype(np.int8) for _ in range(num_agents)]
    stacked = stack_on_links(messages)
    assert stacked.shape == (num_agents * (num_agents - 1), 6) and stacked.dtype == np.int8
    np.testing.assert_array_equal(stacked.reshape(num_agents, num_agents - 1, 6), route(np.array(messages)))
    with pytest.raises(ValueError, match="at least 2 agents, got 1"):
        stack_on_links(messages[:1])


@pytest.mark.parametrize("num_agents", [2, 3, 5])
def test_joining_message_bytes_on_links_equals_stacking_the_messages(num_agents):
    rng = np.random.default_rng(6)
    messages = [(rng.random(6) < 0.5).astype(np.int8) for _ in range(num_agents)]
    joined = join_on_links([message.tobytes() for message in messages])
    assert joined == stack_on_links(messages).tobytes()
    with pytest.raises(ValueError, match="at least 2 agents, got 1"):
        join_on_links([messages[0].tobytes()])


@pytest.mark.parametrize("num_agents", [2, 3, 5])
def test_link_order_lays_items_out_as_route_does(num_agents):
    expected = route(np.arange(num_agents)[:, None]).reshape(-1).tolist()
    assert list(link_order(num_agents)(list(range(num_agents)))) == expected


@pytest.mark.parametrize("num_agents", [1, 0, 2.0, True])
def test_link_order_refuses_fewer_than_two_agents_or_a_non_int(num_agents):
    with pytest.raises(ValueError, match=f"at least 2 agents, got {num_agents!r}"):
        link_order(num_agents)


@pytest.mark.parametrize("num_agents", [2, 3, 4])
def test_unroute_inverts_route_over_leading_dims(num_agents):
    sent = np.random.default_rng(6).random((5, num_agents, 7)) < 0.5
    np.testing.assert_array_equal(unroute(route(sent)), sent)
    with pytest.raises(ValueError, match=r"\(3, 3, 7\)"):
        unroute(np.zeros((3, 3, 7)))


def test_corrupt_links_matches_corrupt_and_silences_on_links():
    rng = np.random.default_rng(7)
    sent = rng.random((4, 3, 5)) < 0.5
    active = rng.random((4, 3)) < 0.6
    flat = corrupt(deliver(sent), 5, BitFlip(0.3, 0.1), np.random.default_rng(8), sender_active=active)
    links = corrupt_links(route(sent), BitFlip(0.3, 0.1), np.random.default_rng(8), sender_active=active)
    np.testing.assert_array_equal(flat, flatten_links(links))
    np.testing.assert_array_equal(links & ~route(active[..., None]), np.zeros_like(links))
    clean = route(sent)
    untouched = corrupt_links(clean, None, None)
    np.testing.assert_array_equal(untouched, clean)
    assert untouched is not clean
    with pytest.raises(ValueError, match=r"\(4, 3\)"):
        corrupt_links(clean, None, None, sender_active=np.ones(3, dtype=bool))
