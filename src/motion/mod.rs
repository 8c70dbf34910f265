//! Motion representation: 69-D pose layout, rotations, canonical frame, blending.
