"""Scene tree: the properties SPEC.md ("The 3D scene") asks of it.

Poses compose as rigid transforms (x_parent = R x_child + p), so a node's
world transform must equal the product of the 4x4 matrices along its chain,
and re-parenting with keep_world=True must leave every world pose unchanged.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from proxops.scene.tree import Pose, SceneTree, drive_rpo, look_at, matrix_to_quat, quat_to_matrix, rpo_scene

finite = st.floats(-100.0, 100.0, allow_nan=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)
quat = (
    st.tuples(*[st.floats(-1.0, 1.0, allow_nan=False)] * 4)
    .filter(lambda q: np.linalg.norm(q) > 0.1)
    .map(lambda q: np.array(q) / np.linalg.norm(q))
)
pose = st.tuples(vec3, quat).map(lambda pq: Pose.from_wxyz(*pq))


@st.composite
def trees(draw, max_nodes=8):
    """A random tree: node i's parent is the root or any earlier node."""
    n = draw(st.integers(2, max_nodes))
    tree = SceneTree()
    paths = []
    for i in range(n):
        parent = draw(st.sampled_from(["/"] + paths))
        path = (parent.rstrip("/")) + f"/n{i}"
        p = draw(pose)
        tree.add(path, p.position_m, p.rotation)
        paths.append(path)
    return tree, paths


@given(quat)
def test_quaternion_round_trip(q):
    r = quat_to_matrix(q)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(r), 1.0)
    q2 = matrix_to_quat(r)
    assert np.allclose(q2, q if q[0] >= 0 else -q, atol=1e-9) or np.allclose(quat_to_matrix(q2), r, atol=1e-12)


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(trees())
def test_world_pose_is_product_of_chain(tree_paths):
    tree, paths = tree_paths
    for node in tree.walk():
        chain = [node, *node.ancestors()][:-1]  # up to, not including, the root
        product = np.eye(4)
        for n in reversed(chain):
            product = product @ n.local.matrix()
        assert np.allclose(node.world().matrix(), product, atol=1e-9)


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(trees(), st.data())
def test_reparent_keep_world_keeps_every_world_pose(tree_paths, data):
    tree, _ = tree_paths
    nodes = list(tree.walk())
    node = data.draw(st.sampled_from(nodes))
    banned = {n.path for n in tree.walk(node.path)} | {node.path}
    targets = ["/"] + [n.path for n in nodes if n.path not in banned]
    new_parent = data.draw(st.sampled_from(targets))
    before = {id(n): n.world().matrix() for n in tree.walk()}
    tree.reparent(node.path, new_parent, keep_world=True)
    assert node.parent is tree.get(new_parent)
    for n in tree.walk():
        assert np.allclose(n.world().matrix(), before[id(n)], atol=1e-7), n.path


@pytest.mark.slow
@settings(max_examples=30, deadline=None)
@given(trees(), pose)
def test_reparent_without_keep_world_keeps_local_pose(tree_paths, parent_pose):
    tree, paths = tree_paths
    tree.add("/other", parent_pose.position_m, parent_pose.rotation)
    node = tree.get(paths[0])
    local = node.local
    tree.reparent(paths[0], "/other", keep_world=False)
    assert node.local is local
    assert node.world().isclose(parent_pose @ local, atol=1e-9)


def test_reparent_refuses_cycles_and_lookup_errors():
    tree = SceneTree()
    tree.add("/a")
    tree.add("/a/b")
    with pytest.raises(ValueError, match="own subtree"):
        tree.reparent("/a", "/a/b")
    with pytest.raises(KeyError, match="/nope"):
        tree.get("/nope")
    with pytest.raises(ValueError, match="already exists"):
        tree.add("/a/b")
    with pytest.raises(ValueError, match="shape"):
        tree.set_pose("/a", [1.0, 2.0])


def test_paths_and_change_tracking():
    tree = SceneTree()
    tree.add("/a", (1.0, 0.0, 0.0))
    tree.add("/a/b", (0.0, 2.0, 0.0))
    tree.drain_changed()
    tree.set_pose("/a", (3.0, 0.0, 0.0))
    assert tree.drain_changed() == {"/a"}
    assert np.allclose(tree.world("/a/b").position_m, [3.0, 2.0, 0.0])
    assert tree.to_dict()["nodes"]["/a/b"]["world_position_m"] == [3.0, 2.0, 0.0]


@pytest.mark.slow
@given(vec3.filter(lambda v: np.linalg.norm(v - [0.127, 0, 0]) > 1e-3))
def test_rpo_scene_follows_the_truth_and_points_at_the_port(r):
    tree = rpo_scene((0.127, 0.0, 0.0))
    drive_rpo(tree, r, r + 0.01)
    inspector = tree.world("/inspector")
    assert np.allclose(inspector.position_m, r)
    to_port = np.array([0.127, 0.0, 0.0]) - r
    assert np.allclose(inspector.rotation[:, 0], to_port / np.linalg.norm(to_port), atol=1e-9)
    assert np.allclose(tree.world("/estimate").position_m, r + 0.01)
    # the camera rides on the inspector
    assert tree.world("/inspector/camera").isclose(inspector)


def test_look_at_along_up_is_still_a_rotation():
    r = look_at(np.zeros(3), (0.0, 0.0, 5.0))
    assert np.allclose(r @ r.T, np.eye(3)) and np.allclose(r[:, 0], [0, 0, 1])
