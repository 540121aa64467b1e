<?xml version="1.0" ?>
<!-- Net rotor forces and moments about the CG, in body axes (x forward, y right, z down), computed
     each step by firmware_sim/rotors.py and written to external_reactions/rotor_*/magnitude. -->
<external_reactions>
  <force name="rotor_fx" frame="BODY">
    <location unit="M"><x>0</x><y>0</y><z>0</z></location>
    <direction><x>1</x><y>0</y><z>0</z></direction>
  </force>
  <force name="rotor_fy" frame="BODY">
    <location unit="M"><x>0</x><y>0</y><z>0</z></location>
    <direction><x>0</x><y>1</y><z>0</z></direction>
  </force>
  <force name="rotor_fz" frame="BODY">
    <location unit="M"><x>0</x><y>0</y><z>0</z></location>
    <direction><x>0</x><y>0</y><z>1</z></direction>
  </force>
  <moment name="rotor_mx" frame="BODY">
    <direction><x>1</x><y>0</y><z>0</z></direction>
  </moment>
  <moment name="rotor_my" frame="BODY">
    <direction><x>0</x><y>1</y><z>0</z></direction>
  </moment>
  <moment name="rotor_mz" frame="BODY">
    <direction><x>0</x><y>0</y><z>1</z></direction>
  </moment>
</external_reactions>
