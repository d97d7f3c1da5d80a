# The same closure in Gepetto's example-parallel-robots format.
closed_loop: [[left_tip, right_tip]]
type: [3D]
name_mot: [left_motor, right_motor]
