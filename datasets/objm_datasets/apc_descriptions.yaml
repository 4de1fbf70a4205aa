# Short descriptions of the 39 APC 2016 objects: the descriptions of the paper's tuned prompts
# (Goodwin et al. 2022, Table II: CLIP+ = tuned short descriptions; CLIP++ = an ensemble of "around
# 5 short descriptions" per object in four formats, "A picture of a {}", "A picture of a {}, a
# product", "A {}, a product", "{}": about 20 prompts per class).
#
# Format: a mapping  label: [description, ...]
#   - label: exactly the object name used by the dataset (cam.info.txt / dataset.classes);
#   - each description is what goes into a template's {}: a short visual phrase naming what the
#     camera sees (shape, colour, packaging, brand text printed on it), not the product code
#     ("a box of crayons", not "crayola_24_ct"). Each starts with its own article ("a"/"an"), so a
#     template's article before {} gives way to it ("A picture of a box of crayons").
#   - the FIRST description of a label is its CLIP+ prompt (prompts=apc_descriptions uses only
#     it); all five are the CLIP++ ensemble (prompts=apc_ensemble: 4 formats x 5 = 20 prompts).
# Provenance: written by hand from the products' public catalogue descriptions and photographs
# (not tuned on APC images: the paper's tuned wording is not published; `objm prompts tune
# dataset=apc ...` tunes them on the data). Where a colour was uncertain it is left out.
# Data only, shipped inside objm_datasets (objm_datasets.apc.DESCRIPTIONS_FILE). It is not under
# conf/: every YAML there is a Hydra config option, and this file is no plugin config.
barkely_hide_bones:
  - a bag of rawhide dog bones
  - a pack of dog chews
  - a clear plastic pouch of knotted rawhide bones
  - a package of small white dog bone treats
  - a bag of dog chew bones with a printed label
cherokee_easy_tee_shirt:
  - a folded white t-shirt in plastic wrap
  - a packaged t-shirt
  - a folded cotton t-shirt in a clear bag
  - a children's t-shirt folded flat
  - a piece of clothing in a plastic package
clorox_utility_brush:
  - a scrubbing brush with a handle
  - a cleaning brush
  - a Clorox utility scrub brush
  - a plastic scrub brush with stiff bristles
  - a household cleaning brush in its packaging
cloud_b_plush_bear:
  - a brown teddy bear
  - a plush toy bear
  - a soft stuffed bear
  - a small cuddly teddy bear
  - a stuffed animal bear for a baby
command_hooks:
  - a package of adhesive wall hooks
  - a blister pack of white plastic hooks
  - a Command hooks package
  - a card of removable white wall hooks
  - a pack of small self-adhesive hooks
cool_shot_glue_sticks:
  - a pack of hot glue sticks
  - a bag of clear glue sticks
  - a bundle of translucent hot melt glue sticks
  - a clear plastic package of glue gun sticks
  - a package of mini glue sticks with a printed label
crayola_24_ct:
  - a box of crayons
  - a yellow and green crayon box
  - a box of 24 Crayola crayons
  - a small yellow cardboard box of crayons
  - a box of coloured wax crayons
creativity_chenille_stems:
  - a bag of colourful pipe cleaners
  - a pack of fuzzy craft stems
  - a bundle of multicoloured chenille stems
  - a clear bag of bright pipe cleaners
  - a package of craft pipe cleaners
dasani_water_bottle:
  - a plastic bottle of water
  - a water bottle with a blue label
  - a clear Dasani water bottle
  - a bottle of drinking water
  - a transparent plastic drink bottle with a cap
dove_beauty_bar:
  - a bar of soap in a box
  - a white and blue soap box
  - a Dove beauty bar box
  - a small rectangular soap package
  - a boxed bar of soap
dr_browns_bottle_brush:
  - a baby bottle brush
  - a bottle cleaning brush in a package
  - a Dr. Brown's bottle brush
  - a long handled brush with a sponge tip
  - a baby bottle cleaning brush in blister packaging
easter_turtle_sippy_cup:
  - a turtle shaped sippy cup
  - a child's green cup
  - a plastic sippy cup shaped like a turtle
  - a toddler's drinking cup with a lid
  - a small plastic cup with a turtle face
elmers_washable_no_run_school_glue:
  - a bottle of white school glue
  - a glue bottle with an orange cap
  - an Elmer's school glue bottle
  - a small squeeze bottle of washable glue
  - a white plastic bottle of liquid glue
expo_dry_erase_board_eraser:
  - a whiteboard eraser
  - a blue and black board eraser
  - an Expo dry erase eraser
  - a rectangular felt whiteboard eraser
  - a block shaped board eraser
fiskars_scissors_red:
  - a pair of scissors with red handles
  - a pair of red scissors
  - a pair of Fiskars scissors
  - a pair of small scissors with plastic handles
  - a pair of red-handled scissors in a package
fitness_gear_3lb_dumbbell:
  - a small purple dumbbell
  - a hand weight
  - a 3 pound dumbbell
  - a small coated dumbbell
  - a short dumbbell with two round ends
folgers_classic_roast_coffee:
  - a red can of coffee
  - a coffee canister
  - a red plastic tub of Folgers coffee
  - a can of ground coffee with a lid
  - a Folgers Classic Roast coffee container
hanes_tube_socks:
  - a pack of white socks
  - a bundle of tube socks
  - a package of white Hanes socks
  - a bag of white cotton athletic socks
  - a pack of folded socks with a paper label
i_am_a_bunny_book:
  - a children's picture book with a bunny
  - a small hardcover book
  - a children's board book with a rabbit on the cover
  - a small colourful picture book
  - an I Am a Bunny book
jane_eyre_dvd:
  - a dvd case
  - a movie dvd
  - a Jane Eyre dvd
  - a dvd in a plastic case
  - a film on dvd with a picture cover
kleenex_paper_towels:
  - a roll of paper towels
  - a wrapped paper towel roll
  - a Kleenex paper towel roll
  - a roll of white paper towels in plastic
  - a single roll of kitchen paper towels
kleenex_tissue_box:
  - a box of tissues
  - a tissue box
  - a Kleenex tissue box
  - a cube shaped box of facial tissues
  - a box of facial tissues with a tissue poking out
kyjen_squeakin_eggs_plush_puppies:
  - a box of plush dog toys
  - a pack of plush squeaky eggs
  - a plush dog toy with squeaky eggs
  - a set of soft plush egg toys
  - a squeaky plush dog toy in its packaging
laugh_out_loud_joke_book:
  - a paperback joke book
  - a children's book
  - a book of jokes for kids
  - a small paperback book with a colourful cover
  - a Laugh Out Loud joke book
oral_b_toothbrush_green:
  - a green toothbrush in a package
  - a packaged toothbrush
  - an Oral-B toothbrush with a green handle
  - a toothbrush in a blister pack
  - a green and white toothbrush
oral_b_toothbrush_red:
  - a red toothbrush in a package
  - a packaged toothbrush
  - an Oral-B toothbrush with a red handle
  - a toothbrush in a blister pack
  - a red and white toothbrush
peva_shower_curtain_liner:
  - a folded shower curtain in a package
  - a packaged clear plastic sheet
  - a shower curtain liner
  - a plastic shower liner in its packaging
  - a flat package of folded plastic curtain
platinum_pets_dog_bowl:
  - a metal dog bowl
  - a steel pet bowl
  - a stainless steel dog bowl
  - a round pet food bowl
  - a shiny dog food bowl
rawlings_baseball:
  - a baseball
  - a white ball with red stitches
  - a leather baseball
  - a Rawlings baseball
  - a round white ball
rolodex_jumbo_pencil_cup:
  - a black mesh pencil cup
  - a wire mesh cup
  - a black metal mesh pen holder
  - a large black pencil holder
  - a Rolodex mesh desk cup
safety_first_outlet_plugs:
  - a pack of outlet plugs
  - a blister pack of small white plastic covers
  - a package of electrical outlet covers
  - a pack of child safety socket plugs
  - a card of white outlet protectors
scotch_bubble_mailer:
  - a padded envelope
  - a yellow bubble mailer
  - a Scotch bubble mailer
  - a padded mailing envelope
  - a flat yellow envelope
scotch_duct_tape:
  - a roll of duct tape
  - a roll of grey tape
  - a roll of silver duct tape
  - a Scotch duct tape roll
  - a thick roll of adhesive tape
soft_white_lightbulb:
  - a light bulb in a box
  - a lightbulb package
  - a cardboard box of light bulbs
  - a boxed soft white light bulb
  - a small box with a light bulb on it
staples_index_cards:
  - a pack of index cards
  - a stack of white cards in plastic wrap
  - a Staples index card pack
  - a packet of ruled index cards
  - a small stack of white note cards
ticonderoga_12_pencils:
  - a box of yellow pencils
  - a pencil box
  - a box of Ticonderoga pencils
  - a green and yellow box of pencils
  - a small box of 12 pencils
up_glucose_bottle:
  - a bottle of glucose tablets
  - a small white pill bottle
  - a plastic bottle of glucose tabs
  - an up&up glucose tablet bottle
  - a white plastic medicine bottle
womens_knit_gloves:
  - a pair of knit gloves
  - a pair of black winter gloves
  - a pair of women's knitted gloves
  - a pair of soft stretchy gloves
  - a pair of warm gloves
woods_extension_cord:
  - a coiled extension cord
  - a green power cord
  - a Woods extension cord
  - a bundle of electrical cord
  - a short extension cord with a plug
