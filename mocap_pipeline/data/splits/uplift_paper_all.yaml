# The Uplift and Upsample validation subsets (MPI_HDM05, SFU, MPI_mosh), with every other
# subset in train: the authors' 14 training subsets plus whatever else the archive holds
# (HumanEva, SSM, DFaust, GRAB, SOMA, ...). `uplift_paper` is the authors' exact split.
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
        TotalCapture, Transitions_mocap, WEIZMANN]
val: [MPI_HDM05, SFU, MPI_mosh]
test: []
default: train
