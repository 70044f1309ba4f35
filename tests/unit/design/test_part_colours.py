"""One colour per part: the section PNG's band and legend, the .3dm layers and materials and
the GLB materials all carry terrain.part_colours, read back exactly."""

import io

import numpy as np
import pytest

from embank.design.exports import export_bytes
from embank.design.pictures import section_png
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from embank.terrain.part_colours import PART_RGB, linear_to_srgb, part_colours_hex
from embank.terrain.parts import Part

# rows 0-3 swale, 4-7 front face, 8-11 crest, 12-15 back face, 16-19 outside; 0.5 m cells
FRAME = MapFrame(0.0, 0.0, 0.5, rows=20, cols=20)
STRIPES = np.repeat([1, 2, 3, 4, 0], 4)[:, None].repeat(20, axis=1).astype(np.uint8)
SURFACE = ElevationMap(FRAME, np.fromfunction(lambda r, c: 0.05 * r + 0.01 * c, FRAME.shape))


def test_the_table_gives_every_part_one_colour():
    assert part_colours_hex() == {
        "outside": "#a0a0a0",
        "swale": "#286ec8",
        "front_face": "#e68c1e",
        "crest": "#3ca046",
        "back_face": "#8c5f37",
    }


def test_the_section_png_shows_each_part_it_crosses_in_its_colour():
    from matplotlib.image import imread

    line = np.array([[0.0, 5.0], [10.0, 5.0]])  # along x: the section runs along y
    picture = section_png(SURFACE, SURFACE, line, station_m=5.0, half_width_m=4.0, part=STRIPES)
    pixels = np.round(imread(io.BytesIO(picture))[..., :3] * 255).astype(int).reshape(-1, 3)
    # offsets -4..4 m from y = 5 cross y 1..9: rows 2-18, every part
    for part, rgb in PART_RGB.items():
        assert (pixels == rgb).all(axis=1).sum() > 50, part
    without = (
        np.round(
            imread(io.BytesIO(section_png(SURFACE, SURFACE, line, station_m=5.0)))[..., :3] * 255
        )
        .astype(int)
        .reshape(-1, 3)
    )
    assert not (without == PART_RGB[Part.CREST]).all(axis=1).any()


def test_the_3dm_layers_and_their_materials_have_the_part_colours():
    rhino3dm = pytest.importorskip("rhino3dm")
    model = rhino3dm.File3dm.FromByteArray(export_bytes(SURFACE, "3dm", part=STRIPES))
    layers = {layer.Name: layer for layer in model.Layers}
    for part, rgb in PART_RGB.items():
        layer = layers[part.key]
        assert tuple(layer.Color) == (*rgb, 255)
        material = model.Materials[layer.RenderMaterialIndex]
        assert (material.Name, tuple(material.DiffuseColor)) == (part.key, (*rgb, 255))


def test_the_glb_has_one_primitive_and_material_per_part_in_its_colour():
    pygltflib = pytest.importorskip("pygltflib")
    gltf = pygltflib.GLTF2.load_from_bytes(export_bytes(SURFACE, "glb", part=STRIPES))
    (mesh,) = gltf.meshes
    colours, indices, positions = {}, {}, {}
    for primitive in mesh.primitives:
        material = gltf.materials[primitive.material]
        factor = material.pbrMetallicRoughness.baseColorFactor
        colours[material.name] = tuple(linear_to_srgb(c) for c in factor[:3])
        indices[material.name] = gltf.accessors[primitive.indices].count
        positions[material.name] = gltf.accessors[primitive.attributes.POSITION].count
    assert colours == {p.key: rgb for p, rgb in PART_RGB.items()}
    # a face is on the part of its block's lower-left cell: 19 rows of 19 blocks, the four
    # stripes of 4 rows and the outside's last 3, 2 triangles of 3 indices per block
    assert indices == {p.key: (3 if p is Part.OUTSIDE else 4) * 19 * 6 for p in Part}
    # each primitive holds its own vertices only: its block rows and the row above, 20 each
    assert positions == {p.key: (4 if p is Part.OUTSIDE else 5) * 20 for p in Part}
