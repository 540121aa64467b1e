<?xml version="1.0" ?>
<!-- Bundled F450 mass and inertia; the empty weight is split into a fixed 0.98 kg (70 %) and a payload
     point mass at the CG (nominal 0.42 kg) so a flight can vary the total mass by -30 %..+30 %. -->
<mass_balance>
  <emptywt unit="KG">0.98</emptywt>
  <location name="CG" unit="M">
    <x>0.0</x>
    <y>0.0</y>
    <z>0.0</z>
  </location>
  <ixx unit="KG*M2">0.0190</ixx>
  <iyy unit="KG*M2">0.0190</iyy>
  <izz unit="KG*M2">0.0252</izz>
  <ixy unit="KG*M2">0.0</ixy>
  <ixz unit="KG*M2">0.0</ixz>
  <iyz unit="KG*M2">0.0</iyz>
  <pointmass name="payload">
    <weight unit="KG">0.42</weight>
    <location unit="M">
      <x>0.0</x>
      <y>0.0</y>
      <z>0.0</z>
    </location>
  </pointmass>
</mass_balance>
