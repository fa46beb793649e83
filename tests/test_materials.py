import numpy as np
import pytest

from softregen import materials


def test_cell_types_follow_the_paper():
    assert [m.id for m in materials.CELL_TYPES] == [0, 1, 2, 3, 4]
    assert materials.material("bone").youngs_modulus == 5 * materials.material("soft").youngs_modulus
    # Muscles only differ from soft tissue by the sign of their expansion coefficient.
    assert materials.material(3).cte == -materials.material(4).cte == 0.01
    assert materials.material(1).cte == materials.material(2).cte == 0.0


def test_colour_and_property_tables_index_by_id():
    c = materials.colour_table()
    assert c.shape == (5, 3) and np.all((0 <= c) & (c <= 1))
    assert len({tuple(row) for row in c}) == 5  # every type has its own colour
    e = materials.property_table("youngs_modulus")
    assert e[materials.BONE] == 5e7 and e[materials.EMPTY] == 0


@pytest.mark.parametrize("key", [5, -1, "plastic", 2.0, True])
def test_unknown_material_is_rejected_by_name(key):
    with pytest.raises(ValueError, match="unknown material"):
        materials.material(key)


def test_non_numeric_property_is_rejected():
    with pytest.raises(ValueError, match="not a numeric"):
        materials.property_table("name")
