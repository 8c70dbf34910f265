//! Loading the committed binary body asset (`assets/body/dip_body.bin`).
