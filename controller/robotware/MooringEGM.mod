MODULE MooringEGM
    ! The controller's side of `python -m mooring.plan SCENE --egm [HOST:]PORT` (mooring-stack,
    ! package controller): one EGM joint-mode session in which the PC, the EGM "sensor", streams the verified
    ! plan as one joint setpoint [deg] and speed reference [deg/s] per 4 ms controller cycle.
    !
    ! Controller configuration (RobotStudio: Controller > Configuration > Communication > Transmission
    ! Protocol, then restart the controller):
    !   Name               EGMsensor      (the device name EGMSetupUC uses below)
    !   Type               UDPUC
    !   Remote Address     the PC's address on the controller's network, i.e. HOST of --egm; the PC binds
    !                      only that address (loopback unless it is listed in ControllerConfig.allowed_hosts)
    !   Remote Port Number PORT of --egm (6510 by default)
    !   Local Port Number  0 (any)
    ! The PC's firewall must let UDP in on PORT from the controller. RobotWare option: Externally Guided
    ! Motion (689-1 on RobotWare 6, 3124-1 on RobotWare 7). The motion process mode "default" is used.
    !
    ! Order of operation: 1. put the arm at the plan's start (e.g. the first MoveAbsJ of the module that
    ! `mooring.plan --rapid` writes); the sensor refuses to stream, exit 5, when the feedback is more than
    ! start_tolerance_deg (0.5 deg) away. 2. start `python -m mooring.plan SCENE --egm HOST:PORT` on the PC
    ! (it waits first_message_timeout_s, 30 s). 3. run main() here. The session ends when the sensor stops
    ! answering after the arm has settled on the plan's last point (communication timeout, handled below),
    ! or earlier when the sensor's supervision ends it; the PC's exit code and the JSON's "stream" section
    ! say which. CondTime is longer than any plan so that the convergence condition, which is also met
    ! while the arm tracks a slow reference closely, never ends the motion mid-plan.

    ! Convergence band per joint [deg] around the sensor's reference.
    CONST egm_minmax egm_band := [-0.1, 0.1];
    ! Communication timeout [s]: the arm stops (EGM_STOP_HOLD) when the sensor is silent this long.
    CONST num comm_timeout := 0.5;
    ! Low-pass filter on the references [Hz], EGM sample time [ms] (4 = every controller cycle, the plan's
    ! period), the largest correction [deg] and speed deviation [deg/s] EGM accepts.
    CONST num lp_filter := 20;
    CONST num sample_rate := 4;
    CONST num max_pos_dev := 1000;
    CONST num max_speed_dev := 180;  ! above the plan's fastest joint (J6 v_max 3.0 rad/s = 172 deg/s)
    ! EGMRunJoint: convergence time [s] (longer than any plan), ramp-in time [s], position gain (1: the
    ! planned joints are followed, the speed reference is fed forward; on a silence the arm holds the last
    ! position until comm_timeout, where velocity control, gain 0, would keep the last speed).
    CONST num cond_time := 120;
    CONST num ramp_in := 0.05;
    CONST num pos_gain := 1;
    ! The rope gripper: the same tooldata as the module `mooring.plan --rapid` writes (TCP and load).
    PERS tooldata tRopeGripper := [TRUE,[[0,0,650],[1,0,0,0]],[12,[0,0,250],[1,0,0,0],0.35,0.35,0.05]];

    VAR egmident egm_id;
    VAR egmstate egm_state;

    PROC main()
        EGMReset egm_id;
        EGMGetId egm_id;
        egm_state := EGMGetState(egm_id);
        IF egm_state <= EGM_STATE_CONNECTED THEN
            EGMSetupUC ROB_1, egm_id, "default", "EGMsensor" \Joint \CommTimeout:=comm_timeout;
        ENDIF
        EGMActJoint egm_id \Tool:=tRopeGripper \J1:=egm_band \J2:=egm_band \J3:=egm_band \J4:=egm_band
            \J5:=egm_band \J6:=egm_band \LpFilter:=lp_filter \SampleRate:=sample_rate
            \MaxPosDeviation:=max_pos_dev \MaxSpeedDeviation:=max_speed_dev;
        EGMRunJoint egm_id, EGM_STOP_HOLD \J1 \J2 \J3 \J4 \J5 \J6 \CondTime:=cond_time \RampInTime:=ramp_in
            \PosCorrGain:=pos_gain;
        EGMStop egm_id, EGM_STOP_HOLD;
        EGMReset egm_id;
    ERROR
        IF ERRNO = ERR_UDPUC_COMM THEN
            ! The sensor stopped answering: at the end of a plan, or after its supervision refused to go on.
            TPWrite "MooringEGM: EGM ended by communication timeout; the PC's report says why";
            TRYNEXT;
        ENDIF
    ENDPROC
ENDMODULE
