<?xml version="1.0" ?>

<metrics>
    <wingarea unit="M2">0.016129</wingarea>
    <wingspan unit="M">0.127</wingspan>
    <chord unit="M">0.127</chord>
    <location name="AERORP" unit="M">
        <x>0.0</x>
        <y>0.0</y>
        <z>0.0</z>
    </location>

    <location name="EYEPOINT" unit="M">
        <x>0.0</x>
        <y>0.0</y>
        <z>0.0</z>
    </location>

    <location name="VRP" unit="M">
        <x>0.0</x>
        <y>0.0</y>
        <z>0.0</z>
    </location>
</metrics>

