# Task Completion Score criteria of the paper (appendix, Table "TCS criteria"): five ordered
# milestones per task with weights summing to 1.0. TCS of a rollout = sum of the weights of the
# milestones it completed. Success (SR) = every milestone up to and including `success_milestone`
# (default: the last one) was reached, unless the log states `success` explicitly.
pick_chips_can:
  name: Pick Chips Can
  milestones:
    - {id: move_to_table, weight: 0.2, description: Move forward to the table}
    - {id: hand_in_envelope, weight: 0.2, description: "Move the hand into the grasping envelope without knocking over the can, with the fingertip center within 3 cm of the can axis"}
    - {id: stable_grasp, weight: 0.2, description: Close the fingers and establish a stable grasp with at least two opposing fingers in contact with the can}
    - {id: lift_and_hold, weight: 0.2, description: Lift the can above the table by at least the basket height and maintain the grasp for at least 3 s without slipping}
    - {id: place_in_basket, weight: 0.2, description: Successfully place the can into the basket}
pour_water:
  name: Pour Water
  milestones:
    - {id: reach_container, weight: 0.1, description: Reach toward the container}
    - {id: stable_grasp, weight: 0.2, description: Establish a stable grasp on the container}
    - {id: lift_5cm, weight: 0.2, description: Lift the container at least 5 cm above the table}
    - {id: move_to_target, weight: 0.2, description: Move toward the target while maintaining a stable grasp on the container}
    - {id: pour, weight: 0.3, description: Rotate the wrist and pour water into the target container}
throw_trash:
  name: Throw Trash
  milestones:
    - {id: hand_in_envelope, weight: 0.2, description: "Move the hand into the grasping envelope of the chips can without knocking it over, with the fingertip center within 3 cm of the can axis"}
    - {id: stable_grasp, weight: 0.2, description: Close the fingers and establish a stable grasp with at least two opposing fingers in contact with the object}
    - {id: base_to_bin, weight: 0.2, description: Move the mobile base until the trash bin is within the reachable workspace}
    - {id: release_into_bin, weight: 0.3, description: Release the object such that it falls into the trash bin}
    - {id: bin_undisturbed, weight: 0.1, description: Complete the task without displacing or knocking over the trash bin}
deliver_fruit:
  name: Deliver Fruit
  milestones:
    - {id: bimanual_contact, weight: 0.2, description: Move both hands into the grasping envelope and establish contact with the fruit basket}
    - {id: lift_5cm, weight: 0.2, description: Lift the fruit basket at least 5 cm above the supporting surface using coordinated bimanual grasping}
    - {id: hold_3s, weight: 0.2, description: Maintain the lifted basket for at least 3 s without dropping it}
    - {id: locomotion_stable, weight: 0.2, description: Complete the required locomotion and turning while keeping the basket and its contents stable}
    - {id: place_at_target, weight: 0.2, description: Place the fruit basket at the target location}
push_chair_close_laptop:
  name: Push Chair & Close Laptop
  milestones:
    - {id: contact_chair, weight: 0.2, description: Establish contact between the hand and the back of the chair}
    - {id: push_chair, weight: 0.2, description: Successfully push the chair without losing hand-chair contact}
    - {id: chair_at_target, weight: 0.2, description: Move the chair to the specified target position under the table}
    - {id: reach_behind_lid, weight: 0.2, description: Extend the right hand and successfully reach behind the laptop lid}
    - {id: close_laptop, weight: 0.2, description: Successfully close the laptop}
