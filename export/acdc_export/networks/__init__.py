"""ACDC-Net's parts, one file each: ResNet encoders, light-weight RefineNet decoder,
branch-wise BatchNorm with channel exchange."""
