package tightpack;

import static com.kuka.roboticsAPI.motionModel.BasicMotions.ptp;

import java.util.concurrent.TimeUnit;
import java.util.concurrent.TimeoutException;

import javax.inject.Inject;

import com.kuka.connectivity.fastRobotInterface.ClientCommandMode;
import com.kuka.connectivity.fastRobotInterface.FRIConfiguration;
import com.kuka.connectivity.fastRobotInterface.FRIJointOverlay;
import com.kuka.connectivity.fastRobotInterface.FRISession;
import com.kuka.generated.ioAccess.PartIOGroup;
import com.kuka.generated.ioAccess.SuctionIOGroup;
import com.kuka.generated.ioAccess.VacuumIOGroup;
import com.kuka.roboticsAPI.applicationModel.RoboticsAPIApplication;
import com.kuka.roboticsAPI.deviceModel.JointPosition;
import com.kuka.roboticsAPI.deviceModel.LBR;
import com.kuka.roboticsAPI.motionModel.PositionHold;
import com.kuka.roboticsAPI.motionModel.controlModeModel.PositionControlMode;

/**
 * Robot-side application for the tightpack hardware adapter (FRI 1.15).
 *
 * It moves to the home configuration, opens an FRI session to the tightpack
 * client (UDP port 30200 on the client PC), registers the suction IOs, and
 * then holds position with a joint-position overlay: while the overlay runs
 * (COMMANDING_ACTIVE) the joints follow the client's commands, which the
 * client has already checked against its safety envelope. The robot's own
 * safety configuration (workspace and velocity monitoring, see README.md)
 * stays the independent second layer.
 *
 * The application ends the overlay when the session quality drops, when
 * the client stops sending (the controller's FRI watchdog), or on a safety
 * stop; the operator restarts it from the smartPAD.
 */
public class TightpackFriApp extends RoboticsAPIApplication {
    /** Address of the PC running tightpack (set in the process data). */
    private static final String DEFAULT_CLIENT_IP = "192.170.10.1";
    /** FRI send period (ms); the client plans at this period. */
    private static final int SEND_PERIOD_MS = 5;
    /** Home of the default cell: cup 0.35 m above (0.5, 0) m, top down. */
    private static final double[] HOME_DEG = {0.0, 17.6, 0.0, -93.6, 0.0, 68.8, 0.0};

    @Inject
    private LBR lbr;

    /** Generated from the IO groups of io-config.md. */
    @Inject
    private SuctionIOGroup suction;

    @Inject
    private PartIOGroup part;

    @Inject
    private VacuumIOGroup vacuum;

    @Override
    public void run() {
        // Process data "tightpackClientIp" (String), editable on the smartPAD.
        String ip = DEFAULT_CLIENT_IP;
        Object configured = getApplicationData().getProcessData("tightpackClientIp").getValue();
        if (configured != null && !configured.toString().isEmpty()) {
            ip = configured.toString();
        }
        suction.setVacuumOn(false);

        JointPosition home = new JointPosition(
            Math.toRadians(HOME_DEG[0]), Math.toRadians(HOME_DEG[1]), Math.toRadians(HOME_DEG[2]),
            Math.toRadians(HOME_DEG[3]), Math.toRadians(HOME_DEG[4]), Math.toRadians(HOME_DEG[5]),
            Math.toRadians(HOME_DEG[6]));
        lbr.move(ptp(home).setJointVelocityRel(0.2));

        FRIConfiguration config = FRIConfiguration.createRemoteConfiguration(lbr, ip);
        config.setSendPeriodMilliSec(SEND_PERIOD_MS);
        config.setReceiveMultiplier(1);
        // IOs are only visible to (and writable by) the client when
        // registered here; the names on the wire are "Group.Name".
        config.registerIO(suction.getOutput("VacuumOn"));
        config.registerIO(part.getInput("Present"));
        config.registerIO(vacuum.getInput("Pressure"));

        getLogger().info("tightpack: opening FRI session to " + ip + ":" + config.getPortOnRemote());
        FRISession session = new FRISession(config);
        try {
            // MONITORING_WAIT -> MONITORING_READY once the quality is good.
            session.await(20, TimeUnit.SECONDS);
        } catch (TimeoutException e) {
            getLogger().error("tightpack: client not answering, closing the session");
            session.close();
            return;
        }

        // COMMANDING_WAIT -> COMMANDING_ACTIVE: the client echoes the
        // interpolator position first, then commands.
        FRIJointOverlay overlay = new FRIJointOverlay(session, ClientCommandMode.POSITION);
        PositionHold hold = new PositionHold(new PositionControlMode(), -1, TimeUnit.SECONDS);
        try {
            lbr.move(hold.addMotionOverlay(overlay));
        } catch (Exception e) {
            // Quality loss, client silence or a safety stop end the overlay.
            getLogger().warn("tightpack: overlay ended: " + e.getMessage());
        } finally {
            suction.setVacuumOn(false);
            session.close();
        }
    }
}
