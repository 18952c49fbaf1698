# Train/val/test split of AMASS by subset, as in the AMASS authors' code.
# Subset names changed between releases (SMPL+H G vs SMPL-X N/G): `aliases` maps old
# names to new ones, and names are compared after that mapping, so either spelling works.
# Any subset not listed falls into `default`.
aliases:
  BioMotionLab_NTroje: BMLrub
  MPI_HDM05: HDM05
  Transitions_mocap: Transitions
  SSM_synced: SSM
  MPI_mosh: MoSh
  TCD_handMocap: TCDHands
  MPI_Limits: PosePrior
val: [HumanEva, MPI_HDM05, SFU, MPI_mosh]
test: [Transitions_mocap, SSM_synced]
default: train
