"""Reading: the glTF file into one typed model (spec, model, validate, document, accessors,
the Draco and meshopt decoders, what writers carry over from the source) and the small glTF
builder."""
