"""Every identifier the extension adds to a file or to Blender, in one place."""

# Operators
BAKE = "radiosity.bake"
CANCEL = "radiosity.cancel"
CLEAR = "radiosity.clear"
SET_VIEW = "radiosity.set_view"
TOGGLE_POINTS = "radiosity.toggle_points"

# Scene property group: bpy.types.Scene.radiosity
SCENE_PROPERTY = "radiosity"

# What a bake writes into the file
UV_LAYER = "RadiosityLightmap"  # lightmap UV layer on each baked mesh
IMAGE = "Radiosity Lightmap"  # the float atlas image holding every baked object's lightmap
NODE_IMAGE = "Radiosity"  # Image Texture node
NODE_UV = "Radiosity UV"  # UV Map node naming UV_LAYER
NODE_EMISSION = "Radiosity Emission"  # Emission (strength 1) of the baked radiance
NODE_DIFFUSE = "Radiosity Diffuse"  # Emission of the flat diffuse colour (the seed's first view)
NODE_VIEW = "Radiosity View"  # Mix Shader: baked (0) / diffuse colour (1)
NODE_SWITCH = "Radiosity Switch"  # Mix Shader: original shading (0) / radiosity view (1)
NODE_OUTPUT = "Radiosity Output"  # Material Output added only when a material had none
ADDED_NODES = (NODE_IMAGE, NODE_UV, NODE_EMISSION, NODE_DIFFUSE, NODE_VIEW, NODE_SWITCH, NODE_OUTPUT)
# ID property flags (on objects, meshes, materials) marking what the bake touched
TAG = "radiosity_baked"
