"""Random mutations of a model file's XML tree, for the loaders' fuzz tests (hypothesis)."""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET

from hypothesis import strategies as st


def mutate(draw, root: ET.Element, values) -> ET.Element:
    """1 to 3 mutations of ``root``, in place: an attribute set to a value drawn from
    ``values`` (twice as likely), an element deleted, or an element duplicated beside
    itself. Returns ``root``."""
    for _ in range(draw(st.integers(1, 3))):
        parents = {child: parent for parent in root.iter() for child in parent}
        elem = draw(st.sampled_from(list(root.iter())))
        action = draw(st.sampled_from(["attribute", "attribute", "delete", "duplicate"]))
        if action == "attribute" and elem.attrib:
            key = draw(st.sampled_from(sorted(elem.attrib)))
            elem.set(key, draw(values))
        elif action == "delete" and elem in parents:
            parents[elem].remove(elem)
        elif action == "duplicate" and elem in parents:
            parent = parents[elem]
            parent.insert(list(parent).index(elem), copy.deepcopy(elem))
    return root
