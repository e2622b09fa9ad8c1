"""Every identifier the extension adds to a file or to Blender, in one place.

What a bake adds is recognised by a tag, never by its name, so the user's own nodes, modifiers,
attributes and UV layers are never touched, whatever they are called:

- Datablocks (images, node groups, carrier objects and meshes) carry the ID property TAG, whose value
  says what the datablock is (one of the ROLE_* strings). Their names are only for people; Blender may
  suffix them (".001") when the user already has one of that name.
- Material nodes: a material gets one Group node from a bake, whose node tree is the tagged
  ROLE_SHADER group: the node is ours exactly when its node tree is that group. Beside it, the copy
  of the material's specular response (specular.py): nodes carrying the TAG property with the value
  ROLE_SPECULAR (nodes take custom properties in 4.2 and 5.0, checked).
  A Material Output the bake had to add is named in the material's own TAG property (a dict), with
  whether the bake turned `use_nodes` on, so Clear removes exactly that.
- Modifiers: the bake's Geometry Nodes modifier is recognised by its node group (tagged ROLE_WRITER).
- The lightmap coordinates live in a generated corner attribute whose name is drawn once per file
  (ATTRIBUTE_PREFIX plus random hex, kept in the writer group's ATTRIBUTE_KEY property) and checked
  against every attribute name in the file, so it cannot collide with one of the user's.
- Objects: the shader reads two custom properties, OBJECT_ID and COPY (names a user would not choose,
  removed by Clear); the object's TAG property marks that the bake set them.
"""

# Operators
BAKE = "radiosity.bake"
CANCEL = "radiosity.cancel"
CLEAR = "radiosity.clear"
SET_VIEW = "radiosity.set_view"
TOGGLE_POINTS = "radiosity.toggle_points"

# Scene property group: bpy.types.Scene.radiosity
SCENE_PROPERTY = "radiosity"
# Object property: how many times the scene's lightmap resolution an object gets
OBJECT_LIGHTMAP_SCALE = "radiosity_lightmap_scale"

# The ID property marking what a bake added or set, and its roles
TAG = "radiosity_baker"
ROLE_ATLAS = "atlas"  # the float image holding every baked surface's lightmap
ROLE_SHADER = "shader"  # shader node group: lightmap lookup, store mode and the view switch
ROLE_WRITER = "writer"  # geometry node group: copies lightmap coordinates from a carrier by corner index
ROLE_SPECULAR = "specular"  # material node: part of the copy of the material's shading, its diffuse taken out
ROLE_CARRIER = "carrier"  # object and mesh holding one baked object's lightmap coordinates as vertices
ROLE_OBJECT = "object"  # a user object whose OBJECT_ID / COPY properties the bake set

# Display names of what a bake adds (people read these; code finds things by TAG)
IMAGE = "Radiosity Lightmap"
SHADER_GROUP = "Radiosity Bake"
WRITER_GROUP = "Radiosity Lightmap Coordinates"
MODIFIER = "Radiosity Lightmap"
CARRIER_PREFIX = "Radiosity Carrier "
NODE_GROUP_INSTANCE = "Radiosity Bake"  # the Group node in each material
NODE_OUTPUT = "Radiosity Output"  # Material Output added only when a material had none

# Inside the shader group (the group is ours, so these names are ours too)
VALUE_SHOW_BAKE = "Show Bake"  # 1: the bake, 0: the material's own shading
VALUE_SHOW_DIFFUSE = "Show Diffuse"  # 1: the flat diffuse colour instead of the bake
VALUE_STORE = "Store Irradiance"  # 1: the texel is irradiance / pi, times the material's albedo
IMAGE_NODE = "Lightmap"

# The corner attribute with the lightmap coordinates (u, v) and the baked object's id
ATTRIBUTE_PREFIX = "radiosity_lightmap_"
ATTRIBUTE_KEY = "attribute"  # writer group property holding the drawn attribute name

# Custom properties on user objects, read by the shader's Attribute nodes
OBJECT_ID = "radiosity_baker_id"  # float id >= 1 of a baked object (read as Object attribute)
COPY = "radiosity_baker_copy"  # (du, dv, code) read as Instancer attribute: an atlas offset and
# code = the id of the one object allowed to use it, or COPY_ALL_INSTANCED (every object a
# collection instancer instances), or COPY_NONE
COPY_ALL_INSTANCED = -1.0
COPY_NONE = -2.0
