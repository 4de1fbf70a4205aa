# Candidate descriptions of the 12 classes of the simulated dataset (`dataset=sim`, the built-in
# catalogue robots/objm_robots/world/catalogue.yaml), for `objm prompts tune`:
#   objm prompts tune dataset=sim --candidates pkg://objm_datasets/sim_descriptions.yaml
#
# Format: the simple prompt-file form, a mapping  label: [description, ...]
#   - label: exactly the catalogue's class name (the sim dataset's `classes`);
#   - each description is what goes into a template's {} ("A picture of a {}"), starting with its
#     own article. No description names a colour: every class has twins of two colours and every
#     colour is worn by several classes (the catalogue's palette), so a colour word would favour one
#     twin and point at other classes.
# The first description of each class is the catalogue's own `description`; the others are other
# wordings of what the renderer shows (shape, material, toy), for the tuning to choose from.
# Data only, shipped inside objm_datasets (pkg://objm_datasets/sim_descriptions.yaml). It is not under
# conf/: every YAML there is a Hydra config option, and this file is no plugin config.
duck:
  - a rubber duck
  - a toy duck
  - a bath duck figurine
teddy_bear:
  - a teddy bear
  - a plush toy bear
  - a stuffed animal
football:
  - a football
  - a soccer ball
  - a ball with a pattern of pentagons
toy_brick:
  - a toy building brick
  - a lego brick
  - a plastic brick with studs on top
wooden_block:
  - a wooden building block
  - a jenga block
  - a long rectangular wooden block
domino:
  - a domino tile
  - a domino
  - a flat rectangular game piece
mug:
  - a mug
  - a coffee mug with a handle
  - a cup
cube:
  - a toy cube
  - a small cube
  - a block with square faces
ring:
  - a toy ring
  - a torus
  - a ring-shaped toy
cylinder:
  - a toy cylinder
  - a short cylinder
  - a round toy block
prism:
  - a toy triangular prism
  - a triangular block
  - a wedge-shaped toy block
bunny:
  - a toy bunny
  - a rabbit figurine
  - the Stanford bunny
