_name_: colour_hist
# Bin counts are not stated in the paper; objm's choice (see the extractor's docstring):
hue_bins: 30  # hue bins over OpenCV's [0, 180): 6 units (12 degrees of hue) each
saturation_bins: 32  # saturation bins over [0, 256): 8 units each
pixels: ${oc.select:fidelity.colour_hist_pixels,crop}  # (default crop, set in base.yaml's fidelity block) crop: every pixel of the crop, background included (the paper's "all pixels in an image"); mask: the object's pixels only
