"""ActionDict: the action dict over one array, read by the env and VectorPolicy without re-stacking."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
from swarm_env.policies import make_actions

import swarm_env
from swarm_env.actions import ActionDict


def _hash(obs) -> int:
    return hash(b"".join(np.ascontiguousarray(obs[a][k]).tobytes()
                         for a in obs for k in sorted(obs[a])))


def test_values_are_rows_of_the_array():
    arr = np.arange(10, dtype=np.float32).reshape(2, 5)
    acts = ActionDict(["u_1", "u_2"], arr)
    assert acts.stacked() is arr
    acts["u_2"][0] = 99.0  # an edit in place is an edit of the array
    assert arr[1, 0] == 99.0 and acts.stacked() is arr


@pytest.mark.parametrize("change", [
    lambda d: d.__setitem__("u_1", np.zeros(5, np.float32)),
    lambda d: d.__delitem__("u_1"),
    lambda d: d.update(u_3=np.zeros(5, np.float32)),
    lambda d: d.pop("u_2"),
    lambda d: d.popitem(),
    lambda d: d.setdefault("u_9", np.zeros(5, np.float32)),
    lambda d: d.clear(),
    lambda d: d.__ior__({"u_1": np.zeros(5, np.float32)}),
])
def test_any_change_through_the_dict_api_drops_the_array(change):
    acts = ActionDict(["u_1", "u_2"], np.ones((2, 5), np.float32))
    change(acts)
    assert acts.array is None and acts.stacked() is None


def test_rejects_a_mismatched_array_and_duplicate_names():
    with pytest.raises(ValueError, match="expected"):
        ActionDict(["u_1"], np.ones((2, 5), np.float32))
    assert ActionDict(["u_1", "u_1"], np.ones((2, 5), np.float32)).array is None


def test_pickle_and_copy_keep_values_and_fast_path():
    acts = ActionDict(["u_1", "u_2"], np.arange(10, dtype=np.float32).reshape(2, 5))
    for other in (pickle.loads(pickle.dumps(acts)), copy.deepcopy(acts)):
        assert type(other) is ActionDict and list(other) == ["u_1", "u_2"]
        np.testing.assert_array_equal(other.stacked(), acts.array)
    acts["u_3"] = np.zeros(5, np.float32)
    other = pickle.loads(pickle.dumps(acts))
    assert other.array is None and list(other) == ["u_1", "u_2", "u_3"]


def _episode(wrap, steps=40):
    env = swarm_env.parallel_env(scenario="small-sphere")
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    hashes = []
    for _ in range(steps):
        arr = rng.uniform(-1, 1, (len(env.agents), 5)).astype(np.float32)
        obs, *_ = env.step(wrap(env.agents, arr))
        hashes.append(_hash(obs))
        if not env.agents:
            break
    return hashes


def test_env_reads_the_array_with_the_same_results_as_the_dict():
    plain = _episode(lambda agents, arr: dict(zip(agents, arr.copy())))
    fast = _episode(ActionDict)
    wide = _episode(lambda agents, arr: ActionDict(agents, arr.astype(np.float64)))
    assert fast == plain and wide == plain


def test_env_still_names_a_bad_action():
    env = swarm_env.parallel_env(scenario="small-sphere", missing_actions="zero")
    env.reset(seed=0)
    arr = np.zeros((len(env.agents), 5), np.float32)
    arr[2, 1] = np.nan
    with pytest.raises(ValueError, match=repr(env.agents[2])):
        env.step(ActionDict(env.agents, arr))
    arr[2, 1] = 0.0
    # An ActionDict for fewer agents takes the general path (the others keep still).
    env.step(ActionDict(env.agents[:3], arr[:3]))


def test_make_actions_returns_an_action_dict():
    acts = make_actions(["u_1", "u_2"], np.ones((2, 3)) * 0.5, np.array([1.0, -1.0]), 0.25)
    assert type(acts) is ActionDict
    np.testing.assert_array_equal(acts.stacked()[:, 3], [1.0, -1.0])
    assert acts.stacked().dtype == np.float32 and acts["u_1"][4] == np.float32(0.25)


class _PlainDict:
    """A controller answering with a plain dict (the general path of VectorPolicy)."""

    def __init__(self, inner):
        self.inner = inner

    def reset(self, env, seed=None):
        self.inner.reset(env, seed)

    def act(self, obs):
        return dict(self.inner.act(obs))


def test_vector_policy_same_actions_from_array_and_dict(vector_actions):
    from swarm_env.registry import policy_class

    outs = [vector_actions(factory, 15, 5, scenario="small-sphere")
            for factory in (policy_class("gas"), lambda: _PlainDict(policy_class("gas")()))]
    np.testing.assert_array_equal(outs[0], outs[1])
    assert np.abs(outs[0]).sum() > 0
