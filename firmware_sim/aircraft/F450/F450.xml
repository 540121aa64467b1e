<?xml version="1.0" ?>
<!-- fdid's copy of JSBSim's bundled F450 (jsbsim 1.3.3). See NOTES.md beside this file for what
     changed and why: the rotors are modelled in Python (firmware_sim/rotors.py) and applied here as
     external body forces and moments; the ESC/mixer systems and the absent sensor systems are dropped;
     a payload point mass is added. Metrics, aerodynamics and gear are the bundled files unchanged. -->
<fdm_config name="F450" version="2.0" release="ALPHA">
    <fileheader/>
    <metrics file="Metrics.xml"/>
    <mass_balance file="Mass.xml"/>
    <ground_reactions file="Gear.xml"/>
    <propulsion/>
    <aerodynamics file="Aero.xml"/>
    <external_reactions file="Rotors.xml"/>
</fdm_config>
