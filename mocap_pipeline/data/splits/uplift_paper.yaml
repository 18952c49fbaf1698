# Split used by the Uplift and Upsample paper's code: validate on MPI_HDM05, SFU and
# MPI_mosh, train on every other subset (no test subsets: evaluation is on the target
# datasets).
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
val: [MPI_HDM05, SFU, MPI_mosh]
test: []
default: train
