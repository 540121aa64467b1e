<?xml version="1.0" ?>
<ground_reactions>
	<!-- This is a fake point, JSBSim struggles with a 4-point ground trim -->
	<contact name="Front_Center" type="BOGEY"> 
		<location unit="M">
			<x> -0.1016 </x>
			<y> 0.0 </y>
			<z> -0.1524 </z>
		</location>
		<static_friction>0.8</static_friction>

		<dynamic_friction>0.5</dynamic_friction>

		<rolling_friction>0.02</rolling_friction>

		<spring_coeff unit="N/M"> 3000 </spring_coeff>
		<damping_coeff unit="N/M/SEC"> 100 </damping_coeff>
	</contact>

	<contact name="Aft_Left" type="BOGEY">
		<location unit="M">
			<x> 0.1016 </x>
			<y> -0.1016 </y>
			<z> -0.1524 </z>
		</location>
		<static_friction>0.8</static_friction>

		<dynamic_friction>0.5</dynamic_friction>

		<rolling_friction>0.02</rolling_friction>

		<spring_coeff unit="N/M"> 3000 </spring_coeff>
		<damping_coeff unit="N/M/SEC"> 100 </damping_coeff>
	</contact>

	<contact name="Aft_Right" type="BOGEY">
		<location unit="M">
			<x> 0.1016 </x>
			<y> 0.1016 </y>
			<z> -0.1524 </z>
		</location>
		<static_friction>0.8</static_friction>

		<dynamic_friction>0.5</dynamic_friction>

		<rolling_friction>0.02</rolling_friction>

		<spring_coeff unit="N/M"> 3000 </spring_coeff>
		<damping_coeff unit="N/M/SEC"> 100 </damping_coeff>
	</contact>
	<!-- fdid: structure contact so a flipped or crashing vehicle meets the ground -->
	<contact name="arm_FR" type="STRUCTURE">
		<location unit="M">
			<x> -0.1651 </x>
			<y> 0.1651 </y>
			<z> 0.03 </z>
		</location>
		<static_friction>0.8</static_friction>
		<dynamic_friction>0.5</dynamic_friction>
		<spring_coeff unit="N/M"> 3000 </spring_coeff>
		<damping_coeff unit="N/M/SEC"> 100 </damping_coeff>
	</contact>
	<!-- fdid: structure contact so a flipped or crashing vehicle meets the ground -->
	<contact name="arm_AL" type="STRUCTURE">
		<location unit="M">
			<x> 0.1651 </x>
			<y> -0.1651 </y>
			<z> 0.03 </z>
		</location>
		<static_friction>0.8</static_friction>
		<dynamic_friction>0.5</dynamic_friction>
		<spring_coeff unit="N/M"> 3000 </spring_coeff>
		<damping_coeff unit="N/M/SEC"> 100 </damping_coeff>
	</contact>
	<!-- fdid: structure contact so a flipped or crashing vehicle meets the ground -->
	<contact name="arm_FL" type="STRUCTURE">
		<location unit="M">
			<x> -0.1651 </x>
			<y> -0.1651 </y>
			<z> 0.03 </z>
		</location>
		<static_friction>0.8</static_friction>
		<dynamic_friction>0.5</dynamic_friction>
		<spring_coeff unit="N/M"> 3000 </spring_coeff>
		<damping_coeff unit="N/M/SEC"> 100 </damping_coeff>
	</contact>
	<!-- fdid: structure contact so a flipped or crashing vehicle meets the ground -->
	<contact name="arm_AR" type="STRUCTURE">
		<location unit="M">
			<x> 0.1651 </x>
			<y> 0.1651 </y>
			<z> 0.03 </z>
		</location>
		<static_friction>0.8</static_friction>
		<dynamic_friction>0.5</dynamic_friction>
		<spring_coeff unit="N/M"> 3000 </spring_coeff>
		<damping_coeff unit="N/M/SEC"> 100 </damping_coeff>
	</contact>
	<!-- fdid: structure contact so a flipped or crashing vehicle meets the ground -->
	<contact name="top" type="STRUCTURE">
		<location unit="M">
			<x> 0.0 </x>
			<y> 0.0 </y>
			<z> 0.08 </z>
		</location>
		<static_friction>0.8</static_friction>
		<dynamic_friction>0.5</dynamic_friction>
		<spring_coeff unit="N/M"> 3000 </spring_coeff>
		<damping_coeff unit="N/M/SEC"> 100 </damping_coeff>
	</contact>
</ground_reactions>
