# Train/val/test split of AMASS by subset, as in the AMASS authors' code.
# Subset names changed between releases (SMPL+H G vs SMPL-X N/G): `aliases` maps old
# names to new ones, and names are compared after that mapping, so either spelling works.
# `train` lists the other AMASS subsets (they would fall into `default` anyway): the
# runner uses every listed name to tell whether --input is the archive's top level.
# Any subset not listed falls into `default`.
aliases:
  BioMotionLab_NTroje: BMLrub
  MPI_HDM05: HDM05
  Transitions_mocap: Transitions
  SSM_synced: SSM
  MPI_mosh: MoSh
  TCD_handMocap: TCDHands
  MPI_Limits: PosePrior
train: [ACCAD, BMLhandball, BMLmovi, BioMotionLab_NTroje, CMU, CNRS, DanceDB, DFaust_67,
        EKUT, Eyes_Japan_Dataset, GRAB, HUMAN4D, KIT, MPI_Limits, SOMA, TCD_handMocap,
        TotalCapture, WEIZMANN]
val: [HumanEva, MPI_HDM05, SFU, MPI_mosh]
test: [Transitions_mocap, SSM_synced]
default: train
