# The AMASS split of the Uplift and Upsample paper's code (Einfalt et al., WACV 2023):
# pre-train on exactly these 14 subsets, validate on MPI_HDM05, SFU and MPI_mosh. Every
# other subset (HumanEva, SSM, DFaust, GRAB, SOMA, WEIZMANN, CNRS, ...) is unused by the
# authors: `default: skip` records its files as skipped, "not in the split table" (they
# do not count towards max_skipped_fraction). No test subsets: evaluation is on the
# target datasets. `uplift_paper_all` keeps the older table that trains on every
# unlisted subset.
# Subset names changed between AMASS releases (SMPL+H G vs SMPL-X N/G): `aliases` maps
# the SMPL+H names to the SMPL-X ones and names are compared after that mapping, so
# either release's spelling works.
aliases:
  BioMotionLab_NTroje: BMLrub
  MPI_HDM05: HDM05
  Transitions_mocap: Transitions
  MPI_mosh: MoSh
  TCD_handMocap: TCDHands
  MPI_Limits: PosePrior
train: [ACCAD, BMLhandball, BMLmovi, BioMotionLab_NTroje, CMU, DanceDB, EKUT,
        Eyes_Japan_Dataset, HUMAN4D, KIT, MPI_Limits, TCD_handMocap, TotalCapture,
        Transitions_mocap]
val: [MPI_HDM05, SFU, MPI_mosh]
test: []
default: skip
