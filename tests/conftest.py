import vtdata  # noqa: F401  (MUJOCO_GL=egl before mujoco is imported anywhere)
import pytest

from vtdata.cell.env import PegInsertionEnv


@pytest.fixture(scope="module")
def square_env():
    env = PegInsertionEnv(peg="square")
    yield env
    env.close()
